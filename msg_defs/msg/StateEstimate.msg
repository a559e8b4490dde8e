# Kalman state estimate (paper Eq. 16-18), and what the MPC needs with it.
std_msgs/Header header
float64[] state                # estimated state vector: second-order design, every design
                               # point's [delta x; y - y_op] in turn; pilot-relay design,
                               # [pilot bar, chamber bar, drift bar/s, supply opening,
                               # exhaust opening] (pressures gauge)
float64 predicted_output_pa    # predicted chamber pressure (absolute)
float64 innovation_pa          # measured minus predicted pressure
float64 operating_point_pa     # scheduling variable (absolute)
float64[] weights              # interpolation weight per design point
float64[] reference_preview_pa  # the ReferencePreview of this sample (absolute), for the MPC
