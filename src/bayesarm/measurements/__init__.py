"""Measurements: the data types the likelihood consumes (:mod:`.data`), a dataset with its
calibration/verification split (:mod:`.dataset`), and plausibility checks against the nominal
arm (:mod:`.plausibility`)."""
