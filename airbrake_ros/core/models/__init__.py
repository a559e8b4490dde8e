"""Linear models of the valve and chamber: ``statespace`` (the one discrete-time
state-space type shared by identification, LPV model, Kalman filter and MPC),
``second_order`` (Eq. 3 and its Eq. 5 realisation, the one conversion between them) and
``lpv`` (the LPV model of section 3.3 scheduled on the chamber pressure, the Eq. 4
simplification and the interpolation rule of section 4.3). Imports only ``core``; the
LPV file format is ``system.lpv_file``.
"""
