"""System identification of section 3.2: the maximum-length PRBS excitation, the multirate
q-Markov Cover of the closed loop with recovery of the open-loop Eq. 3 model, and the
least-squares ARX estimate used beside it. Imports only ``core``.
"""
