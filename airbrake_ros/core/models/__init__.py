"""Linear models of the valve and chamber: the SISO state-space type shared by
identification, Kalman filter and MPC, the second-order Eq. 3 / Eq. 5 forms and the LPV
model of section 3.3 scheduled on the chamber pressure. Imports only ``core``.
"""
