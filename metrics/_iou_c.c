/* Compiled kernel of the exact oriented-box intersection volume (optional; metrics/iou.py).
 *
 * The edge formula of metrics/iou.py for pairs in general position, operation for operation in
 * the same arithmetic (same products and sums, so results agree with the numpy kernel to the
 * last bits; only the summation order of the final 12 + 12 + 144 terms may differ):
 * box 2 in box 1's frame, unit-sized, disjoint pairs dropped by the same tolerance test, the
 * same reference point, the 12 + 12 edge lines and the 36 cross lines clipped against the
 * slabs. A pair that the numpy path treats specially (planes to snap to exactly parallel, plane
 * pairs within GRAZE of parallel, lines grazing a slab boundary: the same tests on the pairs
 * with an entry of the relative rotation below GRAZE) is not computed: its flag stays 0 and the
 * caller sends it to the numpy path.
 *
 * Build: setup.py (an optional extension: without a compiler the numpy path is used).
 * Must be compiled without floating-point contraction (-ffp-contract=off) so that a*b + c
 * rounds as numpy does.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define GRAZE 1e-4
#define REL_TOL 1e-12
#define SNAP_SIN 1e-12
#define MAXV 16      /* polygon vertices: 4, at most one more per clipping step */
/* entries below this in magnitude (the numpy path's _TINY slopes and exact zeros) are left to
 * the numpy path; far below any entry of a rotation that is not snapped */
#define TINY_ENTRY 1e-100

static inline double max2(double x, double y) { return x > y ? x : y; }
static inline double min2(double x, double y) { return x < y ? x : y; }
/* numpy's maximum/minimum: NaN propagates; inputs here are finite, plain comparisons do. */

/* 1/6 sum len * weight over the 12 edges of one box, in that box's frame (see _edge_lines):
 * M[k][m] = M_{k,m}, own/oth half extents, off this box's centre in the other's frame,
 * H[s][k] heights of the reference point below this box's planes. */
static double edge_lines(const double M[3][3], const double own[3], const double oth[3],
                         const double off[3], const double H[2][3])
{
    double total = 0.0;
    double inv[3][3], hw[3][3];
    for (int k = 0; k < 3; k++)
        for (int m = 0; m < 3; m++) {
            inv[k][m] = 1.0 / M[k][m];
            hw[k][m] = fabs(inv[k][m]) * oth[m];
        }
    for (int j = 0; j < 3; j++) {
        int k = (j + 1) % 3, l = (j + 2) % 3;
        for (int sa = 0; sa < 2; sa++) {
            for (int sb = 0; sb < 2; sb++) {
                double lo = -INFINITY, hi = INFINITY;
                for (int m = 0; m < 3; m++) {
                    double pk = M[k][m] * own[k], pl = M[l][m] * own[l];
                    double t = sa == 0 ? off[m] + pk : off[m] - pk;
                    double y0 = sb == 0 ? t + pl : t - pl;
                    double cen = y0 * (-inv[j][m]);
                    lo = max2(lo, cen - hw[j][m]);
                    hi = min2(hi, cen + hw[j][m]);
                }
                hi = min2(hi, own[j]);
                lo = max2(lo, -own[j]);
                double len = max2(hi - lo, 0.0);
                total += len * H[sa][k] * H[sb][l];
            }
        }
    }
    return total / 3.0;
}

/* 1/6 sum len * weight over the 36 lines plane(box 1) & plane(box 2) (see _cross_lines). */
static double cross_lines(const double R[3][3], const double a[3], const double b[3],
                          const double cp[3], const double H1[2][3], const double H2[2][3])
{
    static const double SP[2] = {1.0, -1.0};
    double total = 0.0;
    for (int k = 0; k < 3; k++) {
        int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
        for (int m = 0; m < 3; m++) {
            int m1 = (m + 1) % 3, m2 = (m + 2) % 3;
            double Ra = R[k1][m], Rb = R[k2][m];
            double sin2 = Ra * Ra;
            sin2 += Rb * Rb;
            double i2 = 1.0 / sin2;
            double isin = sqrt(i2);
            double PA = R[k][m] * a[k];
            double g0[2] = {-cp[m] - PA, -cp[m] + PA};
            double S[4], bound[4], Ag[4];
            S[0] = -(Rb * isin);
            S[1] = Ra * isin;
            S[2] = R[k][m2] * isin;
            S[3] = -(R[k][m1] * isin);
            bound[0] = a[k1];
            bound[1] = a[k2];
            bound[2] = b[m1];
            bound[3] = b[m2];
            Ag[0] = Ra * i2;
            Ag[1] = Rb * i2;
            double RR = R[k][m] * i2;
            RR *= -1.0;
            Ag[2] = R[k][m1] * RR;
            Ag[3] = R[k][m2] * RR;
            double A0[2] = {cp[m1], cp[m2]};
            double A1[2] = {R[k][m1] * a[k], R[k][m2] * a[k]};
            double f2 = fabs(R[k][m]) + 1.0;
            f2 = sin2 * isin / f2;
            double inv[4], hw[4], q[4], F[4];
            double Elo[4][2], Ehi[4][2];
            for (int c = 0; c < 4; c++) {
                inv[c] = 1.0 / S[c];
                hw[c] = fabs(inv[c]) * bound[c];
                q[c] = -(Ag[c] * inv[c]);
                F[c] = b[m] * q[c];
                double E0 = g0[0] * q[c], E1 = g0[1] * q[c];
                if (c >= 2) {
                    double C = A0[c - 2] * inv[c], D = A1[c - 2] * inv[c];
                    E0 -= C + D;
                    E1 -= C - D;
                }
                Elo[c][0] = E0 - hw[c];
                Elo[c][1] = E1 - hw[c];
                double hw2 = hw[c] * 2.0;
                Ehi[c][0] = Elo[c][0] + hw2;
                Ehi[c][1] = Elo[c][1] + hw2;
            }
            double sgn = R[k][m] < 0 ? -1.0 : 1.0;
            double dsc = isin * sgn, wsc = f2 * sgn;
            for (int s = 0; s < 2; s++) {
                double hf = H1[s][k];
                for (int sig = 0; sig < 2; sig++) {
                    double lo = -INFINITY, hi = INFINITY;
                    for (int c = 0; c < 4; c++) {
                        double Fs = sig == 0 ? F[c] : -F[c];
                        lo = max2(lo, Elo[c][s] + Fs);
                        hi = min2(hi, Ehi[c][s] + Fs);
                    }
                    double len = max2(hi - lo, 0.0);
                    double hg = H2[sig][m];
                    double G = sgn * (hg * SP[sig]);
                    double d = s == 0 ? hf - G : hf + G;
                    d = d * d;
                    d *= dsc;
                    double w = hf * hf + hg * hg;
                    w *= wsc;
                    w -= d;
                    total += len * w * SP[s] * SP[sig];
                }
            }
        }
    }
    return total / 6.0;
}

/* Clip the convex polygon (U, V)[0..*count) by c0 + cu u + cv v <= 0 (as _sh_step). */
static void sh_step(double *U, double *V, int *count, double c0, double cu, double cv)
{
    double d[MAXV], nU[MAXV], nV[MAXV];
    int n = *count, out = 0;
    for (int i = 0; i < n; i++)
        d[i] = c0 + cu * U[i] + cv * V[i];
    for (int i = 0; i < n; i++) {
        int j = i + 1 >= n ? 0 : i + 1;
        int in = d[i] <= 0, inn = d[j] <= 0;
        if (in) {
            nU[out] = U[i];
            nV[out] = V[i];
            out++;
        }
        if (in != inn) {
            double tt = d[i] / (d[i] - d[j]);
            nU[out] = U[i] + tt * (U[j] - U[i]);
            nV[out] = V[i] + tt * (V[j] - V[i]);
            out++;
        }
    }
    memcpy(U, nU, sizeof(double) * out);
    memcpy(V, nV, sizeof(double) * out);
    *count = out;
}

/* Volume by Sutherland-Hodgman clipping of the 12 faces (as _clip_faces), for pairs with no
 * exactly parallel planes: V = 1/3 sum_f h_f area_f, nearly coplanar same-orientation faces
 * sharing one dividing line. */
static double clip_faces(const double R[3][3], const double RT[3][3], const double c[3],
                         const double a[3], const double b[3], const double cp[3],
                         const double H1[2][3], const double H2[2][3])
{
    static const double SP[2] = {1.0, -1.0};
    double total[2] = {0.0, 0.0};
    for (int box = 0; box < 2; box++) {
        const double (*M)[3] = box == 0 ? R : RT;
        const double *own = box == 0 ? a : b, *oth = box == 0 ? b : a;
        const double *off = box == 0 ? cp : c;
        const double (*H)[3] = box == 0 ? H1 : H2;
        for (int k = 0; k < 3; k++) {
            int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
            for (int s = 0; s < 2; s++) {
                double S = SP[s];
                double U[MAXV] = {own[k1], -own[k1], -own[k1], own[k1]};
                double V[MAXV] = {own[k2], own[k2], -own[k2], -own[k2]};
                int count = 4;
                for (int m = 0; m < 3 && count > 0; m++) {
                    int m1 = (m + 1) % 3, m2 = (m + 2) % 3;
                    double term = M[k][m] * own[k];
                    for (int sig = 0; sig < 2 && count > 0; sig++) {
                        double G = SP[sig];
                        double c0 = G * (S * term + off[m]) - oth[m];
                        double cu = G * M[k1][m], cv = G * M[k2][m];
                        if (box == 1) {
                            /* box-2 face (k, s) against box-1 plane (m, sigma) */
                            double Rmk = R[m][k];
                            double sin2 = R[m1][k] * R[m1][k] + R[m2][k] * R[m2][k];
                            if (sin2 < GRAZE * GRAZE && sin2 > 0 && G * S * Rmk > 0) {
                                double d0 = S * (Rmk * G * a[m] + cp[k]) - b[k];
                                double du = S * R[m1][k], dv = S * R[m2][k];
                                double e0 = d0 + du * (R[m1][k] * S * b[k] + c[m1])
                                    + dv * (R[m2][k] * S * b[k] + c[m2]);
                                double e1 = du * R[m1][k1] + dv * R[m2][k1];
                                double e2 = du * R[m1][k2] + dv * R[m2][k2];
                                c0 = -e0;
                                cu = -e1;
                                cv = -e2;
                            }
                        }
                        sh_step(U, V, &count, c0, cu, cv);
                    }
                }
                double cr = 0.0;
                for (int i = 0; i < count; i++) {
                    int j = i + 1 >= count ? 0 : i + 1;
                    cr += U[i] * V[j] - U[j] * V[i];
                }
                double area = 0.5 * fabs(cr);
                total[box] += H[s][k] * area;
            }
        }
    }
    return (total[0] + total[1]) / 3.0;
}

/* A pair with an entry of R below GRAZE: 2 if a plane pair is to be snapped to exactly parallel
 * (the numpy path takes it), 1 if face clipping must (a plane pair within GRAZE of parallel, or
 * a line grazing a slab boundary: the checks of _snap and _degenerate), else 0. */
static int degenerate(const double R[3][3], const double c[3], const double a[3],
                      const double b[3], const double cp[3], double tol, double lscale)
{
    static const double SP[2] = {1.0, -1.0};
    double sq[3][3];
    for (int k = 0; k < 3; k++)
        for (int m = 0; m < 3; m++)
            sq[k][m] = R[k][m] * R[k][m];
    for (int k = 0; k < 3; k++)
        for (int m = 0; m < 3; m++) {
            double s2 = sq[(k + 1) % 3][m] + sq[(k + 2) % 3][m];
            if (s2 < SNAP_SIN * SNAP_SIN && sq[k][m] > 0.25)
                return 2;                   /* to be snapped: the numpy path */
            if (s2 < GRAZE * GRAZE)
                return 1;                   /* nearly parallel planes */
        }
    /* edges of one box along j against the other's slab m (M = R, then R^T) */
    for (int box = 0; box < 2; box++) {
        const double *own = box == 0 ? a : b, *oth = box == 0 ? b : a;
        const double *off = box == 0 ? cp : c;
        for (int j = 0; j < 3; j++)
            for (int m = 0; m < 3; m++) {
                double Mjm = box == 0 ? R[j][m] : R[m][j];
                if (!(fabs(Mjm) < GRAZE))
                    continue;
                int k = (j + 1) % 3, l = (j + 2) % 3;
                double pk = (box == 0 ? R[k][m] : R[m][k]) * own[k];
                double pl = (box == 0 ? R[l][m] : R[m][l]) * own[l];
                double lim = 4.0 * lscale * fabs(Mjm) + tol;
                for (int sa = 0; sa < 2; sa++)
                    for (int sb = 0; sb < 2; sb++) {
                        double y0 = off[m] + SP[sa] * pk + SP[sb] * pl;
                        if (fabs(fabs(y0) - oth[m]) <= lim)
                            return 1;
                    }
            }
    }
    /* cross lines against their four clipping slabs */
    for (int k = 0; k < 3; k++) {
        int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
        for (int m = 0; m < 3; m++) {
            int m1 = (m + 1) % 3, m2 = (m + 2) % 3;
            double Ra = R[k1][m], Rb = R[k2][m];
            double sin2 = Ra * Ra;
            sin2 += Rb * Rb;
            double i2 = 1.0 / sin2;
            double isin = sqrt(i2);
            double S[4] = {-(Rb * isin), Ra * isin, R[k][m2] * isin, -(R[k][m1] * isin)};
            double bound[4] = {a[k1], a[k2], b[m1], b[m2]};
            double RR = R[k][m] * i2;
            RR *= -1.0;
            double Ag[4] = {Ra * i2, Rb * i2, R[k][m1] * RR, R[k][m2] * RR};
            double PA = R[k][m] * a[k];
            double g0[2] = {-cp[m] - PA, -cp[m] + PA};
            double A0[2] = {cp[m1], cp[m2]};
            double A1[2] = {R[k][m1] * a[k], R[k][m2] * a[k]};
            for (int ci = 0; ci < 4; ci++) {
                if (!(fabs(S[ci]) < GRAZE))
                    continue;
                double lim = 4.0 * lscale * fabs(S[ci]) + tol;
                for (int s = 0; s < 2; s++)
                    for (int sig = 0; sig < 2; sig++) {
                        double A = (g0[s] + SP[sig] * b[m]) * Ag[ci];
                        if (ci >= 2)
                            A += A0[ci - 2] + SP[s] * A1[ci - 2];
                        if (fabs(fabs(A) - bound[ci]) <= lim)
                            return 1;
                    }
            }
        }
    }
    return 0;
}

/* Normalised intersection volume of box [-a, a] and box (R, c, b) (box 1's frame, unit-sized):
 * 1 and *vol set when computed, 0 when the pair needs the numpy path. */
static int volume_rel(const double R[3][3], const double c[3], const double a[3],
                      const double b[3], double *vol)
{
    double cp[3], e1[3], e2[3], lo1[3], hi1[3], lo2[3], hi2[3];
    for (int m = 0; m < 3; m++) {
        cp[m] = -(R[0][m] * c[0] + R[1][m] * c[1] + R[2][m] * c[2]);
        e1[m] = fabs(R[0][m]) * a[0] + fabs(R[1][m]) * a[1] + fabs(R[2][m]) * a[2];
    }
    for (int k = 0; k < 3; k++)
        e2[k] = fabs(R[k][0]) * b[0] + fabs(R[k][1]) * b[1] + fabs(R[k][2]) * b[2];
    for (int i = 0; i < 3; i++) {
        lo1[i] = max2(-a[i], c[i] - e2[i]);
        hi1[i] = min2(a[i], c[i] + e2[i]);
        lo2[i] = max2(-b[i], cp[i] - e1[i]);
        hi2[i] = min2(b[i], cp[i] + e1[i]);
    }
    double scale = max2(max2(a[0], a[1]), a[2]) + max2(max2(b[0], b[1]), b[2])
        + max2(max2(fabs(c[0]), fabs(c[1])), fabs(c[2]));
    double tol = REL_TOL * scale;
    double g1 = min2(min2(hi1[0] - lo1[0], hi1[1] - lo1[1]), hi1[2] - lo1[2]);
    double g2 = min2(min2(hi2[0] - lo2[0], hi2[1] - lo2[1]), hi2[2] - lo2[2]);
    if (!(g1 > tol && g2 > tol)) {
        *vol = 0.0;
        return 1;
    }
    int small = 0;
    for (int k = 0; k < 3; k++)
        for (int m = 0; m < 3; m++) {
            double x = fabs(R[k][m]);
            if (!(x >= TINY_ENTRY))
                return 0;                   /* (nearly) exact zeros: the numpy path */
            small |= x < GRAZE;
        }
    int degen = small ? degenerate(R, c, a, b, cp, tol, 2.0 * scale) : 0;
    if (degen == 2)
        return 0;
    double o[3], op[3], H1[2][3], H2[2][3], RT[3][3];
    for (int i = 0; i < 3; i++)
        o[i] = 0.5 * (lo1[i] + hi1[i]);
    for (int m = 0; m < 3; m++)
        op[m] = R[0][m] * o[0] + R[1][m] * o[1] + R[2][m] * o[2] + cp[m];
    for (int i = 0; i < 3; i++) {
        H1[0][i] = a[i] - o[i];
        H1[1][i] = a[i] + o[i];
        H2[0][i] = b[i] - op[i];
        H2[1][i] = b[i] + op[i];
        for (int j = 0; j < 3; j++)
            RT[i][j] = R[j][i];
    }
    double v;
    if (degen) {
        v = clip_faces(R, RT, c, a, b, cp, H1, H2);
    } else {
        v = edge_lines(R, a, b, cp, H1);
        v += edge_lines(RT, b, a, c, H2);
        v += cross_lines(R, a, b, cp, H1, H2);
    }
    double vmax = min2(a[0] * a[1] * a[2], b[0] * b[1] * b[2]) * 8.0;
    *vol = v < 0.0 ? 0.0 : (v > vmax ? vmax : v);
    return 1;
}

/* One pair from (R, t, size) of both boxes (row-major 3x3, world frame): as _relative, then
 * the kernel; the normalised volume, L (largest extent) and the IoU as _iou_flat. */
static int pair(const double *R1, const double *t1, const double *s1, const double *R2,
                const double *t2, const double *s2, double *vol, double *L_out, double *iou)
{
    double R[3][3], c[3], a[3], b[3], d[3];
    for (int k = 0; k < 3; k++)
        for (int m = 0; m < 3; m++)
            R[k][m] = R1[0 * 3 + k] * R2[0 * 3 + m] + R1[1 * 3 + k] * R2[1 * 3 + m]
                + R1[2 * 3 + k] * R2[2 * 3 + m];
    double L = max2(max2(max2(s1[0], s1[1]), s1[2]), max2(max2(s2[0], s2[1]), s2[2]));
    double inv = 1.0 / L;
    for (int i = 0; i < 3; i++)
        d[i] = (t2[i] - t1[i]) * inv;
    for (int k = 0; k < 3; k++) {
        c[k] = R1[0 * 3 + k] * d[0] + R1[1 * 3 + k] * d[1] + R1[2 * 3 + k] * d[2];
        a[k] = (0.5 * inv) * s1[k];
        b[k] = (0.5 * inv) * s2[k];
    }
    double v;
    if (!volume_rel(R, c, a, b, &v))
        return 0;
    double v1 = (s1[0] * inv) * (s1[1] * inv) * (s1[2] * inv);
    double v2 = (s2[0] * inv) * (s2[1] * inv) * (s2[2] * inv);
    double x = v / (v1 + v2 - v);
    *vol = v;
    *L_out = L;
    *iou = x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x);
    return 1;
}

static int get(PyObject *obj, Py_buffer *view, Py_ssize_t n, int writable, const char *name)
{
    if (PyObject_GetBuffer(obj, view, (writable ? PyBUF_WRITABLE : 0) | PyBUF_C_CONTIGUOUS
                           | PyBUF_FORMAT) < 0)
        return -1;
    if (view->len != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes, got %zd", name, n, view->len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static void release(Py_buffer *v, int n)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&v[i]);
}

/* get() for the n objects o[0..n-1] into v[0..n-1] (writable from index first_writable on);
 * on an error the views already taken are released and -1 returned. */
static int get_all(PyObject **o, Py_buffer *v, const Py_ssize_t *len, int n, int first_writable,
                   const char *const *names)
{
    for (int i = 0; i < n; i++)
        if (get(o[i], &v[i], len[i], i >= first_writable, names[i]) < 0) {
            release(v, i);
            return -1;
        }
    return 0;
}

/* pairs(R1, t1, s1, R2, t2, s2, vol, L, iou, ok): C-contiguous float64 (n, 3, 3) / (n, 3)
 * inputs, float64 (n,) outputs and a uint8 (n,) flag (1: computed). Returns the number of
 * pairs left to the numpy path. */
static PyObject *py_pairs(PyObject *self, PyObject *args)
{
    PyObject *o[10];
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "nOOOOOOOOOO", &n, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9]))
        return NULL;
    Py_buffer v[10];
    const Py_ssize_t dsz = (Py_ssize_t)sizeof(double);
    const Py_ssize_t len[10] = {9 * n * dsz, 3 * n * dsz, 3 * n * dsz, 9 * n * dsz, 3 * n * dsz,
                                3 * n * dsz, n * dsz, n * dsz, n * dsz, n};
    static const char *const names[10] = {"R1", "t1", "s1", "R2", "t2", "s2", "vol", "L", "iou",
                                          "ok"};
    if (get_all(o, v, len, 10, 6, names) < 0)
        return NULL;
    const double *R1 = v[0].buf, *t1 = v[1].buf, *s1 = v[2].buf;
    const double *R2 = v[3].buf, *t2 = v[4].buf, *s2 = v[5].buf;
    double *vol = v[6].buf, *L = v[7].buf, *iou = v[8].buf;
    unsigned char *ok = v[9].buf;
    Py_ssize_t left = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        ok[i] = (unsigned char)pair(R1 + 9 * i, t1 + 3 * i, s1 + 3 * i, R2 + 9 * i, t2 + 3 * i,
                                    s2 + 3 * i, vol + i, L + i, iou + i);
        left += !ok[i];
    }
    Py_END_ALLOW_THREADS
    release(v, 10);
    return PyLong_FromSsize_t(left);
}

/* rel(R, c, a, b, vol, ok): pairs-last float64 R (3, 3, n), c, a, b (3, n) in box 1's frame
 * (unit-sized, as _volume_rel), vol (n,) and the uint8 flag ok (n,). Returns the number of
 * pairs left to the numpy path. */
static PyObject *py_rel(PyObject *self, PyObject *args)
{
    PyObject *o[6];
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "nOOOOOO", &n, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5]))
        return NULL;
    Py_buffer v[6];
    const Py_ssize_t dsz = (Py_ssize_t)sizeof(double);
    const Py_ssize_t len[6] = {9 * n * dsz, 3 * n * dsz, 3 * n * dsz, 3 * n * dsz, n * dsz, n};
    static const char *const names[6] = {"R", "c", "a", "b", "vol", "ok"};
    if (get_all(o, v, len, 6, 4, names) < 0)
        return NULL;
    const double *Rp = v[0].buf, *cp = v[1].buf, *ap = v[2].buf, *bp = v[3].buf;
    double *vol = v[4].buf;
    unsigned char *ok = v[5].buf;
    Py_ssize_t left = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        double R[3][3], c[3], a[3], b[3];
        for (int k = 0; k < 3; k++) {
            for (int m = 0; m < 3; m++)
                R[k][m] = Rp[(3 * k + m) * n + i];
            c[k] = cp[k * n + i];
            a[k] = ap[k * n + i];
            b[k] = bp[k * n + i];
        }
        ok[i] = (unsigned char)volume_rel(R, c, a, b, vol + i);
        left += !ok[i];
    }
    Py_END_ALLOW_THREADS
    release(v, 6);
    return PyLong_FromSsize_t(left);
}

/* one(30 floats: R1 row-major, t1, s1, R2, t2, s2): the IoU of one validated pair as pairs(),
 * or None when the pair needs the numpy path. */
static PyObject *py_one(PyObject *self, PyObject *args)
{
    double x[30];
    if (!PyArg_ParseTuple(args, "dddddddddddddddddddddddddddddd", &x[0], &x[1], &x[2], &x[3],
                          &x[4], &x[5], &x[6], &x[7], &x[8], &x[9], &x[10], &x[11], &x[12],
                          &x[13], &x[14], &x[15], &x[16], &x[17], &x[18], &x[19], &x[20],
                          &x[21], &x[22], &x[23], &x[24], &x[25], &x[26], &x[27], &x[28],
                          &x[29]))
        return NULL;
    double vol, L, iou;
    if (!pair(x, x + 9, x + 12, x + 15, x + 24, x + 27, &vol, &L, &iou))
        Py_RETURN_NONE;
    return PyFloat_FromDouble(iou);
}

/* A single rotation orthonormal to 1e-13 with det near 1, in the arithmetic of
 * metrics.iou._clean_rotation. */
static int clean_rotation(const double *r)
{
    double a = r[0], b = r[1], c = r[2], d = r[3], e = r[4], f = r[5], g = r[6], h = r[7],
        k = r[8];
    double err = fabs(a * a + d * d + g * g - 1.0);
    err = max2(err, fabs(b * b + e * e + h * h - 1.0));
    err = max2(err, fabs(c * c + f * f + k * k - 1.0));
    err = max2(err, fabs(a * b + d * e + g * h));
    err = max2(err, fabs(a * c + d * f + g * k));
    err = max2(err, fabs(b * c + e * f + h * k));
    double det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g);
    return err <= 1e-13 && fabs(det - 1.0) <= 1e-6;
}

/* pair(R1, t1, size1, R2, t2, size2): the IoU of one unbatched pair given as float64
 * C-contiguous buffers of shapes (3, 3) and (3,), all finite (and below 1e100 in magnitude),
 * positive extents, rotations orthonormal to 1e-13; None when the pair needs the numpy path;
 * NotImplemented for any other input (the caller's general path then checks it). */
static PyObject *py_pair(PyObject *self, PyObject *args)
{
    PyObject *o[6];
    if (!PyArg_ParseTuple(args, "OOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5]))
        return NULL;
    double x[30];
    int pos = 0;
    for (int i = 0; i < 6; i++) {
        int rot = i == 0 || i == 3;
        Py_buffer v;
        if (!PyObject_CheckBuffer(o[i]) ||
            PyObject_GetBuffer(o[i], &v, PyBUF_ND | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0) {
            PyErr_Clear();
            Py_RETURN_NOTIMPLEMENTED;
        }
        int ok = v.format != NULL && strcmp(v.format, "d") == 0 && v.itemsize == 8
            && v.ndim == (rot ? 2 : 1) && v.shape[0] == 3 && (!rot || v.shape[1] == 3);
        if (ok) {
            memcpy(x + pos, v.buf, (rot ? 9 : 3) * sizeof(double));
            pos += rot ? 9 : 3;
        }
        PyBuffer_Release(&v);
        if (!ok)
            Py_RETURN_NOTIMPLEMENTED;
    }
    for (int i = 0; i < 30; i++)
        if (!(fabs(x[i]) < 1e100))
            Py_RETURN_NOTIMPLEMENTED;
    for (int i = 0; i < 3; i++)
        if (!(x[12 + i] > 0) || !(x[27 + i] > 0))
            Py_RETURN_NOTIMPLEMENTED;
    if (!clean_rotation(x) || !clean_rotation(x + 15))
        Py_RETURN_NOTIMPLEMENTED;
    double vol, L, iou;
    if (!pair(x, x + 9, x + 12, x + 15, x + 24, x + 27, &vol, &L, &iou))
        Py_RETURN_NONE;
    return PyFloat_FromDouble(iou);
}

/* numpy's maximum / minimum: a NaN operand gives NaN */
static inline double npmax(double x, double y) { return (x >= y || x != x) ? x : y; }
static inline double npmin(double x, double y) { return (x <= y || x != x) ? x : y; }

/* bounds(ax, n, G, co, si, h, L, K): _SymPairs.bounds for n intervals, elementwise in the
 * same arithmetic: G (41, n) the gathered per-pair rows (R 9, c 3, b 3, aF 2, at 2, hy, yc,
 * rho, r x c 9, chord 2, r . c 3, rB_e 3, flux 2), co, si the cosine and sine of the interval
 * midpoints, h the half widths; L, K (n,) outputs. */
static PyObject *py_bounds(PyObject *self, PyObject *args)
{
    int ax;
    Py_ssize_t n;
    PyObject *o[6];
    if (!PyArg_ParseTuple(args, "inOOOOOO", &ax, &n, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5]))
        return NULL;
    if (ax < 0 || ax > 2) {
        PyErr_SetString(PyExc_ValueError, "ax: 0, 1 or 2");
        return NULL;
    }
    Py_buffer v[6];
    const Py_ssize_t dsz = (Py_ssize_t)sizeof(double);
    const Py_ssize_t len[6] = {41 * n * dsz, n * dsz, n * dsz, n * dsz, n * dsz, n * dsz};
    static const char *const names[6] = {"G", "co", "si", "h", "L", "K"};
    if (get_all(o, v, len, 6, 4, names) < 0)
        return NULL;
    const double *G = v[0].buf, *CO = v[1].buf, *SI = v[2].buf, *Hh = v[3].buf;
    double *Lo = v[4].buf, *Ko = v[5].buf;
    const int i_ = (ax + 1) % 3, j_ = (ax + 2) % 3;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t p = 0; p < n; p++) {
#define ROW(r) G[(Py_ssize_t)(r) * n + p]
        double R[3][3], w[3][3], c[3], b[3], aF[2], at[2], chord[2], rc[3], rB_e[3], flux[2];
        for (int k = 0; k < 3; k++)
            for (int m = 0; m < 3; m++) {
                R[k][m] = ROW(3 * k + m);
                w[k][m] = ROW(22 + 3 * k + m);
            }
        for (int k = 0; k < 3; k++) {
            c[k] = ROW(9 + k);
            b[k] = ROW(12 + k);
            rc[k] = ROW(33 + k);
            rB_e[k] = ROW(36 + k);
        }
        for (int f = 0; f < 2; f++) {
            aF[f] = ROW(15 + f);
            at[f] = ROW(17 + f);
            chord[f] = ROW(31 + f);
            flux[f] = ROW(39 + f);
        }
        double hy = ROW(19), yc = ROW(20), rho = ROW(21);
#undef ROW
        double co = CO[p], si = SI[p], h = Hh[p];
        double slack = rho * h;
        double D[2][3], B[2][3], Cs[3], C[3], tw[2][3], nc[2], aD[2][3], aB[2][3];
        for (int m = 0; m < 3; m++) {
            double d0 = co * R[i_][m] + si * R[j_][m];
            double d1 = co * R[j_][m] - si * R[i_][m];
            D[0][m] = d0;
            D[1][m] = d1;
            B[0][m] = d1;
            B[1][m] = -d0;
            Cs[m] = R[ax][m];
            C[m] = fabs(Cs[m]);
            tw[0][m] = co * w[j_][m] - si * w[i_][m];
            tw[1][m] = -(co * w[i_][m] + si * w[j_][m]);
        }
        nc[0] = co * c[i_] + si * c[j_];
        nc[1] = co * c[j_] - si * c[i_];
        double rB_n[2], rB_t[2][3], n_e[3], n_t[2][3], seg[2][3], rF_r[2][3];
        for (int f = 0; f < 2; f++)
            for (int m = 0; m < 3; m++) {
                aD[f][m] = fabs(D[f][m]);
                aB[f][m] = fabs(B[f][m]);
            }
        for (int f = 0; f < 2; f++) {
            rB_n[f] = b[0] * aD[f][0] + b[1] * aD[f][1] + b[2] * aD[f][2];
            for (int m = 0; m < 3; m++)
                rB_t[f][m] = b[(m + 1) % 3] * aB[f][(m + 2) % 3]
                    + b[(m + 2) % 3] * aB[f][(m + 1) % 3];
        }
        for (int m = 0; m < 3; m++)
            n_e[m] = sqrt(npmax(1.0 - C[m] * C[m], 0.0));
        double hh = 0.5 * hy;
        for (int f = 0; f < 2; f++) {
            double afat = aF[f] * at[f], cm = npmin(chord[f], hy);
            double atat = at[f] * at[f];
            double atc = atat * chord[f], at3 = pow(at[f], 3.0), hat = hy * at[f] * at[f];
            for (int m = 0; m < 3; m++) {
                n_t[f][m] = sqrt(npmax(1.0 - B[f][m] * B[f][m], 0.0));
                double Dmax = npmin(aD[f][m] + h, n_e[m]);
                double Bmax = npmin(aB[f][m] + h, n_e[m]);
                double Bmin = npmax(aB[f][m] - h, 0.0);
                double nmin = sqrt(npmax(1.0 - Dmax * Dmax, C[m] * C[m]));
                double t1 = afat * npmin(cm, at[f] * Bmax / C[m]);
                double t2 = Dmax * npmin(npmin(atc / nmin, at3 / (1.5 * C[m])), hat / Bmin);
                seg[f][m] = t1 + t2;
                rF_r[f][m] = at[f] * aB[f][m] + hh * C[m];
            }
        }
        double Lp = 0.0, Kp = 0.0;
        for (int sg = 0; sg < 2; sg++) {
            double sgn = sg == 0 ? 1.0 : -1.0;
            double addL = 0.0, addK = 0.0;
            for (int f = 0; f < 2; f++) {
                double sa = sgn * aF[f];
                int far = fabs(sa - nc[f]) - rB_n[f] > slack;
                double q[3];
                for (int m = 0; m < 3; m++) {
                    q[m] = sa * D[f][m] + yc * Cs[m] - rc[m];
                    far |= fabs(q[m]) - rF_r[f][m] - b[m] > slack;
                    double g = (fabs(-sa * B[f][m] - w[ax][m]) - at[f] * aD[f][m] - rB_e[m])
                        / n_e[m];
                    far |= (n_e[m] > 1e-9 ? g : -INFINITY) > slack;
                    g = (fabs(sa * Cs[m] - yc * D[f][m] - tw[f][m]) - hh * aD[f][m]
                         - rB_t[f][m]) / n_t[f][m];
                    far |= (n_t[f][m] > 1e-9 ? g : -INFINITY) > slack;
                }
                double cut[3];
                int any = 0;
                for (int m = 0; m < 3; m++) {
                    double r = rF_r[f][m] + slack;
                    cut[m] = (double)((q[m] + r >= b[m]) && (q[m] - r <= b[m]))
                        + (double)((q[m] - r <= -b[m]) && (q[m] + r >= -b[m]));
                    any |= cut[m] > 0;
                }
                int meets = !far && any;
                double kf = 0.0;
                for (int m = 0; m < 3; m++)
                    kf += (cut[m] > 0 ? seg[f][m] : 0.0) * cut[m];
                if (f == 0) {
                    addL = meets ? flux[f] : 0.0;
                    addK = meets ? kf : 0.0;
                } else {
                    addL += meets ? flux[f] : 0.0;
                    addK += meets ? kf : 0.0;
                }
            }
            Lp += addL;
            Kp += addK;
        }
        Lo[p] = Lp;
        Ko[p] = Kp;
    }
    Py_END_ALLOW_THREADS
    release(v, 6);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"bounds", py_bounds, METH_VARARGS, "Bounds of the certified symmetric search."},
    {"pair", py_pair, METH_VARARGS, "IoU of one box pair given as float64 arrays, or None."},
    {"one", py_one, METH_VARARGS, "IoU of one box pair (world frame), or None."},
    {"pairs", py_pairs, METH_VARARGS, "IoU and normalised volumes of box pairs (world frame)."},
    {"rel", py_rel, METH_VARARGS, "Normalised volumes of box pairs in box 1's frame."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_iou_c",
    "Compiled kernel of the exact box-intersection volume (general-position pairs).", -1,
    methods,
};

PyMODINIT_FUNC PyInit__iou_c(void) { return PyModule_Create(&module); }
