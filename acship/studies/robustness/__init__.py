"""The measurement-robustness study (D30): noisy sensors and the EKF against the truth (:mod:`study`)."""
