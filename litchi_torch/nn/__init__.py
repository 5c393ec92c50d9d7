"""The torch side of the ops: differentiable, exportable twins of the runtime's numpy / OpenCV steps
(:mod:`.masks`, :mod:`.ncc`, :mod:`.triangulate`), stereo rectification (:mod:`.rectify`) and the
tensor input checks (:mod:`.checks`)."""
