/* Compiled kernels of the scoring path (optional; the numpy / Python code is the reference).
 *
 * greedy(): the greedy matching of posebench.scoring.matching, all thresholds of one prediction
 * at once as a bit set. Predictions come in matching order (grouped, a new group flagged);
 * each tries its candidate pairs in its preference order and, at every threshold where the
 * pair's condition holds, the prediction is still unmatched and the pair's GT is still free,
 * takes that GT. Word-wide AND / OR over the thresholds: the same matches as the reference,
 * which processes one prediction rank of many groups at a time.
 *
 * voc_rows(): the all-point AP (posebench's exact protocol) of rows of true-positive flags,
 * the same terms as metrics.ap.average_precision_voc summed in numpy's pairwise order.
 *
 * legacy_ap_rows(): the legacy (NOCS / SPD) AP of rows of true-positive flags in rank order,
 * from each row's true positives only (metrics.ap._voc_legacy_rows_each): float32 recall,
 * float64 precision, the suffix maximum over the true positives, and the sum of the selected
 * terms in numpy's pairwise order (np.add.reduce of a contiguous float64 array: 0.0 plus the
 * pairwise sum: blocks of 8 accumulators up to 128 terms, halves rounded to multiples of 8
 * above), so the numbers are the reference's bit for bit.
 *
 * Build: setup.py (an optional extension). Compiled without floating-point contraction.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

static int get(PyObject *obj, Py_buffer *view, Py_ssize_t n, int writable, const char *name)
{
    if (PyObject_GetBuffer(obj, view, (writable ? PyBUF_WRITABLE : 0) | PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    if (view->len != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes, got %zd", name, n, view->len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static unsigned char REV[256];   /* bit order reversed within a byte (LSB first <-> packbits) */

static void release(Py_buffer *v, int n)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&v[i]);
}

/* greedy(order, seg, newgrp, gl, maxn, T, cond, a, b, n_a, n_b, tp, msb, gid, hit)
 *
 * P predictions, K pairs (local ids 0..K-1), W = ceil(T / 64) words per bit set.
 * order (K,) int64: the pairs, each prediction's run in its preference order; seg (P + 1,)
 * int64: prediction p's run is order[seg[p]:seg[p + 1]]; newgrp (P,) uint8: p starts a group;
 * gl (K,) int64: the pair's GT by its index in the group (< maxn).
 * The condition, either cond (K, nb) uint8, each pair's T bits packed LSB first (nb =
 * ceil(T / 8)), or (cond None) the grid a (n_a, K), b (n_b, K) uint8 with T = n_a * n_b and
 * threshold i * n_b + j holding iff a[i, k] and b[j, k].
 * Output tp (P, nb) uint8: the prediction's matched thresholds (packbits order if msb, else LSB
 * first); hit (None, or (N, nb) uint8, LSB first) receives the thresholds at which GT gid[k]
 * (gid (K,) int64) is taken. */
static PyObject *py_greedy(PyObject *self, PyObject *args)
{
    PyObject *o_order, *o_seg, *o_new, *o_gl, *o_cond, *o_a, *o_b, *o_tp, *o_gid, *o_hit;
    Py_ssize_t maxn, T, n_a, n_b;
    int msb;
    if (!PyArg_ParseTuple(args, "OOOOnnOOOnnOpOO", &o_order, &o_seg, &o_new, &o_gl, &maxn, &T,
                          &o_cond, &o_a, &o_b, &n_a, &n_b, &o_tp, &msb, &o_gid, &o_hit))
        return NULL;
    Py_buffer v[9];
    int nv = 0;
    if (PyObject_GetBuffer(o_order, &v[0], PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    nv = 1;
    const Py_ssize_t K = v[0].len / 8;
    const Py_ssize_t nb = (T + 7) / 8, W = (T + 63) / 64;
    int grid = o_cond == Py_None, with_hit = o_hit != Py_None;
    if (PyObject_GetBuffer(o_new, &v[1], PyBUF_C_CONTIGUOUS) < 0)
        goto fail;
    nv = 2;
    const Py_ssize_t P = v[1].len;
    if (get(o_seg, &v[2], (P + 1) * 8, 0, "seg") < 0)
        goto fail;
    nv = 3;
    if (get(o_gl, &v[3], K * 8, 0, "gl") < 0)
        goto fail;
    nv = 4;
    if (get(o_tp, &v[4], P * nb, 1, "tp") < 0)
        goto fail;
    nv = 5;
    if (grid) {
        if (T != n_a * n_b || n_b > 64) {
            PyErr_SetString(PyExc_ValueError, "grid: T must be n_a * n_b with n_b <= 64");
            goto fail;
        }
        if (get(o_a, &v[5], n_a * K, 0, "a") < 0)
            goto fail;
        nv = 6;
        if (get(o_b, &v[6], n_b * K, 0, "b") < 0)
            goto fail;
        nv = 7;
    } else {
        if (get(o_cond, &v[5], K * nb, 0, "cond") < 0)
            goto fail;
        nv = 6;
    }
    Py_ssize_t N = 0;
    Py_buffer vg, vh;
    if (with_hit) {
        if (get(o_gid, &vg, K * 8, 0, "gid") < 0)
            goto fail;
        if (PyObject_GetBuffer(o_hit, &vh, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0) {
            PyBuffer_Release(&vg);
            goto fail;
        }
        N = vh.len / (nb ? nb : 1);
        v[nv++] = vg;
        v[nv++] = vh;
    }
    const int64_t *order = v[0].buf, *seg = v[2].buf, *gl = v[3].buf;
    const unsigned char *newgrp = v[1].buf;
    unsigned char *tp = v[4].buf;
    const unsigned char *cond = grid ? NULL : v[5].buf;
    const unsigned char *A = grid ? v[5].buf : NULL, *B = grid ? v[6].buf : NULL;
    const int64_t *gid = with_hit ? v[nv - 2].buf : NULL;
    unsigned char *hit = with_hit ? v[nv - 1].buf : NULL;

    /* check the indices before any write */
    for (Py_ssize_t p = 0; p <= P; p++)
        if (seg[p] < 0 || seg[p] > K || (p && seg[p] < seg[p - 1])) {
            PyErr_SetString(PyExc_ValueError, "seg out of range");
            goto fail;
        }
    for (Py_ssize_t k = 0; k < K; k++)
        if (order[k] < 0 || order[k] >= K || gl[k] < 0 || gl[k] >= maxn
            || (with_hit && (gid[k] < 0 || gid[k] >= N))) {
            PyErr_SetString(PyExc_ValueError, "pair index out of range");
            goto fail;
        }

    uint64_t *mem = PyMem_Calloc((size_t)(maxn + 3) * (size_t)W + 1, sizeof(uint64_t));
    if (mem == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    uint64_t *state = mem, *c = mem + maxn * W, *avail = c + W, *got = avail + W;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t p = 0; p < P; p++) {
        Py_ssize_t q0 = seg[p], q1 = seg[p + 1];
        if (p == 0 || newgrp[p])   /* a new group: every GT free */
            memset(state, 0, (size_t)maxn * (size_t)W * sizeof(uint64_t));
        for (Py_ssize_t w = 0; w < W; w++) {
            avail[w] = ~(uint64_t)0;
            got[w] = 0;
        }
        for (Py_ssize_t q = q0; q < q1; q++) {
            Py_ssize_t k = (Py_ssize_t)order[q];
            memset(c, 0, (size_t)W * sizeof(uint64_t));
            if (grid) {
                uint64_t pat = 0;
                for (Py_ssize_t j = 0; j < n_b; j++)
                    pat |= (uint64_t)(B[j * K + k] != 0) << j;
                if (pat)
                    for (Py_ssize_t i = 0; i < n_a; i++) {
                        if (!A[i * K + k])
                            continue;
                        Py_ssize_t pos = i * n_b, w = pos >> 6, s = pos & 63;
                        c[w] |= pat << s;
                        if (s && s + n_b > 64)
                            c[w + 1] |= pat >> (64 - s);
                    }
            } else {
                memcpy(c, cond + k * nb, (size_t)nb);   /* little-endian words, LSB first */
            }
            uint64_t *h = state + gl[k] * W, any = 0;
            for (Py_ssize_t w = 0; w < W; w++) {
                uint64_t take = c[w] & avail[w] & ~h[w];
                h[w] |= take;
                avail[w] &= ~take;
                got[w] |= take;
                c[w] = take;
                any |= take;
            }
            if (with_hit && any) {
                unsigned char *hr = hit + gid[k] * nb, *cb = (unsigned char *)c;
                for (Py_ssize_t x = 0; x < nb; x++)
                    hr[x] |= cb[x];
            }
        }
        unsigned char *out = tp + p * nb, *gb = (unsigned char *)got;
        if (msb)
            for (Py_ssize_t x = 0; x < nb; x++)
                out[x] = REV[gb[x]];
        else
            memcpy(out, gb, (size_t)nb);
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(mem);
    release(v, nv);
    Py_RETURN_NONE;
fail:
    release(v, nv);
    return NULL;
}

/* numpy's pairwise sum of a contiguous float64 array (DOUBLE_pairwise_sum) */
static double pairwise(const double *a, Py_ssize_t n)
{
    if (n < 8) {
        double res = -0.0;
        for (Py_ssize_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8], res;
        Py_ssize_t i;
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    Py_ssize_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise(a, n2) + pairwise(a + n2, n - n2);
}

/* legacy_ap_rows(tp, m, n_gt, out): tp (R, m) uint8 (0/1) in rank order, n_gt (R,) int64 (> 0),
 * out (R,) float64. */
static PyObject *py_legacy_ap_rows(PyObject *self, PyObject *args)
{
    PyObject *o_tp, *o_n, *o_out;
    Py_ssize_t m;
    if (!PyArg_ParseTuple(args, "OnOO", &o_tp, &m, &o_n, &o_out))
        return NULL;
    Py_buffer v[3];
    if (PyObject_GetBuffer(o_n, &v[1], PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    const Py_ssize_t R = v[1].len / 8;
    if (get(o_tp, &v[0], R * m, 0, "tp") < 0) {
        PyBuffer_Release(&v[1]);
        return NULL;
    }
    if (get(o_out, &v[2], R * 8, 1, "out") < 0) {
        release(v, 2);
        return NULL;
    }
    const unsigned char *tp = v[0].buf;
    const int64_t *n_gt = v[1].buf;
    double *out = v[2].buf;
    for (Py_ssize_t i = 0; i < R; i++)
        if (n_gt[i] <= 0) {
            release(v, 3);
            PyErr_SetString(PyExc_ValueError, "n_gt must be positive");
            return NULL;
        }
    double *buf = PyMem_Malloc((size_t)(2 * m + 2) * sizeof(double));
    Py_ssize_t *pos = PyMem_Malloc((size_t)(m + 1) * sizeof(Py_ssize_t));
    if (buf == NULL || pos == NULL) {
        PyMem_Free(buf);
        PyMem_Free(pos);
        release(v, 3);
        return PyErr_NoMemory();
    }
    double *env = buf, *terms = buf + m + 1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < R; i++) {
        const unsigned char *row = tp + i * m;
        Py_ssize_t k = 0;
        for (Py_ssize_t x = 0; x < m; x++)
            if (row[x])
                pos[k++] = x;
        /* precision at the j-th true positive (cum = j + 1), float64; its suffix maximum */
        double run = 0.0;
        for (Py_ssize_t j = k - 1; j >= 0; j--) {
            double prec = (double)(j + 1) / (double)(pos[j] + 1);
            run = (j == k - 1 || prec > run) ? prec : run;
            env[j] = run;
        }
        const float fn = (float)n_gt[i];
        double prev = 0.0, last = 0.0;
        Py_ssize_t nt = 0;
        for (Py_ssize_t j = 0; j < k; j++) {
            double rec = (double)((float)(j + 1) / fn);
            if (rec != prev)
                terms[nt++] = (rec - prev) * env[j];
            prev = rec;
            last = rec;
        }
        if (last != 1.0)
            terms[nt++] = (1.0 - last) * 0.0;
        out[i] = 0.0 + pairwise(terms, nt);
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(buf);
    PyMem_Free(pos);
    release(v, 3);
    Py_RETURN_NONE;
}

/* voc_rows(tp, m, order, ends, n_gt, out): the all-point AP of metrics.ap.average_precision_voc
 * (legacy=False) per row of tp (R, m) uint8 (0/1, input order): cumulative TP in the rank order
 * order (m,) int64, curve points after the ranks ends (G,) int64 (ascending, < m), precision
 * TP_g / (end_g + 1), its suffix maximum env_g, and the pairwise sum (numpy's order) of all G
 * terms (TP_g - TP_{g-1}) * env_g, divided by n_gt (R,) int64 (rows with n_gt 0 are the
 * caller's: NaN). out (R,) float64. */
static PyObject *py_voc_rows(PyObject *self, PyObject *args)
{
    PyObject *o_tp, *o_order, *o_ends, *o_n, *o_out;
    Py_ssize_t m;
    if (!PyArg_ParseTuple(args, "OnOOOO", &o_tp, &m, &o_order, &o_ends, &o_n, &o_out))
        return NULL;
    Py_buffer v[5];
    int nv = 0;
    if (PyObject_GetBuffer(o_n, &v[0], PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    nv = 1;
    const Py_ssize_t R = v[0].len / 8;
    if (PyObject_GetBuffer(o_ends, &v[1], PyBUF_C_CONTIGUOUS) < 0)
        goto fail;
    nv = 2;
    const Py_ssize_t G = v[1].len / 8;
    if (get(o_tp, &v[2], R * m, 0, "tp") < 0)
        goto fail;
    nv = 3;
    if (get(o_order, &v[3], m * 8, 0, "order") < 0)
        goto fail;
    nv = 4;
    if (get(o_out, &v[4], R * 8, 1, "out") < 0)
        goto fail;
    nv = 5;
    const int64_t *n_gt = v[0].buf, *ends = v[1].buf, *order = v[3].buf;
    const unsigned char *tp = v[2].buf;
    double *out = v[4].buf;
    for (Py_ssize_t x = 0; x < m; x++)
        if (order[x] < 0 || order[x] >= m) {
            PyErr_SetString(PyExc_ValueError, "order out of range");
            goto fail;
        }
    for (Py_ssize_t g = 0; g < G; g++)
        if (ends[g] < 0 || ends[g] >= m || (g && ends[g] <= ends[g - 1])) {
            PyErr_SetString(PyExc_ValueError, "ends out of range");
            goto fail;
        }
    double *buf = PyMem_Malloc((size_t)(2 * G + 1) * sizeof(double));
    int64_t *cum = PyMem_Malloc((size_t)(G + 1) * sizeof(int64_t));
    if (buf == NULL || cum == NULL) {
        PyMem_Free(buf);
        PyMem_Free(cum);
        PyErr_NoMemory();
        goto fail;
    }
    double *env = buf, *terms = buf + G;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < R; i++) {
        const unsigned char *row = tp + i * m;
        int64_t c = 0;
        Py_ssize_t g = 0;
        for (Py_ssize_t x = 0; x < m && g < G; x++) {
            c += row[order[x]] != 0;
            if (x == ends[g])
                cum[g++] = c;
        }
        double run = 0.0;
        for (Py_ssize_t j = G - 1; j >= 0; j--) {
            double prec = (double)cum[j] / (double)(ends[j] + 1);
            run = (j == G - 1 || prec > run) ? prec : run;
            env[j] = run;
        }
        for (Py_ssize_t j = 0; j < G; j++)
            terms[j] = (double)(cum[j] - (j ? cum[j - 1] : 0)) * env[j];
        out[i] = (0.0 + pairwise(terms, G)) / (double)n_gt[i];
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(buf);
    PyMem_Free(cum);
    release(v, nv);
    Py_RETURN_NONE;
fail:
    release(v, nv);
    return NULL;
}

static PyMethodDef methods[] = {
    {"voc_rows", py_voc_rows, METH_VARARGS, "All-point AP of rows of TP flags."},
    {"greedy", py_greedy, METH_VARARGS, "Greedy matching at every threshold (bit sets)."},
    {"legacy_ap_rows", py_legacy_ap_rows, METH_VARARGS, "Legacy AP of rows of TP flags."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels_c",
    "Compiled kernels of the scoring path: greedy matching, legacy AP rows.", -1, methods,
};

PyMODINIT_FUNC PyInit__kernels_c(void)
{
    for (int x = 0; x < 256; x++) {
        unsigned char r = 0;
        for (int b = 0; b < 8; b++)
            if (x & (1 << b))
                r |= (unsigned char)(0x80 >> b);
        REV[x] = r;
    }
    return PyModule_Create(&module);
}
