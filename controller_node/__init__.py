"""Control laws (one module each), Kalman velocity estimator, delay-bound analysis (cores) and node adapter."""
