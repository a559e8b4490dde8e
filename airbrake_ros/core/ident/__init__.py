"""System identification of section 3.2: ``prbs`` (the maximum-length PRBS excitation),
``qmarkov`` (the multirate q-Markov Cover of the closed loop with recovery of the
open-loop Eq. 3 model), ``arx`` (the least-squares ARX estimate used beside it) and
``fit`` (the NRMSE fit of the validation). Imports only ``core``.
"""
