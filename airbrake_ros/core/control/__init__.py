"""Controllers and estimators of the bench: the paper's PID (Eq. 1), the incremental MPC
(Eq. 6-15, closed form or QP), the Kalman filter (Eq. 16-18) and the gain scheduling of
section 4.3 (banks of designs interpolated by the reference pressure; the designs from an
LPV model in ``designs``). Each controller has ``make_step(measured, reference)``. Imports
only ``core``.
"""
