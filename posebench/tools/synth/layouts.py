"""The on-disk layouts ``posebench synth --layout`` writes: name -> what it writes.

``wild6d`` is the generator's own layout (:mod:`posebench.tools.synth.generate`); every other
layout generates a split first and rewrites it into a dataset's files, so that the dataset's
loader, the methods' frame readers and the protocols run end to end on data made here. The
writer of each is its own module (``<name>_layout.py``, or :mod:`~.nocs_layout` for both NOCS
layouts). ``posebench synth --help`` lists this table.
"""
from __future__ import annotations

__all__ = ["LAYOUTS"]

#: layout -> one line on what it writes (the split, the folders).
LAYOUTS: dict[str, str] = {
    "wild6d": "the default: the Wild6D layout (OUT/test_set/ or OUT/<cat>/ for train)",
    "camera25": "the camera preset's train split in the NOCS layout (OUT/CAMERA/, "
                "Shape-Prior _label.pkl, obj_models/)",
    "real275": "as camera25, in REAL275's files (OUT/Real/); with --split test the preset's "
               "test split as REAL275's preprocessed test set (Real/test/, exact _mask.png, "
               "obj_models/real_test/)",
    "housecat6d": "the preset's test split as HouseCat6D test scenes (OUT/test_scene<K>/)",
    "omni6dpose": "the preset's test split in the Omni6DPose ROPE layout (OUT/ROPE/, OUT/Meta/)",
    "redwood75": "the camera preset's bottle, bowl and mug videos as REDWOOD75 samples "
                 "(OUT/redwood/, OUT/redwood75/annotations.json)",
}
