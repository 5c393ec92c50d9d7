"""Fitting the judge of candidate circles (torch for the CNN judge and its centre map, numpy for the
logistic judge): the recogniser's own candidates on images with per-fruit truth (:mod:`.fit`)."""
