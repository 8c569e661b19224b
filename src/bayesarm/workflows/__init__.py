"""Commands end to end on a dataset: calibrate and compare (:mod:`.calibration`), which error model
the data support (:mod:`.model_selection`), prior sensitivity, the next experiment."""
