"""What is learnt from simulated and recorded runs: accuracy predicted before the job
(``predict``: the paper's controller as one vectorised batch; ``predict_missions``: the
improved controller's whole missions), and a unit's calibration (``calibrate``)."""
