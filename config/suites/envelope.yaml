# The bench's operating envelope (issue 11, section 1): the paper's step tests and complex
# profile, and every kind of profile a brake bench engineer runs at 5.8 bar supply: ABS
# modulation (sine, triangle, square), low-pressure holds and steps, fine staircases,
# near-supply holds with a panic release, ramps of 2 to 20 bar/s. Each name is a file in
# config/scenarios/. `airbrake compare --suite envelope --out DIR` runs them all with each
# controller and writes the scoreboard (doc/scenarios.md).
airbrake_suite:
  ros__parameters:
    description: "the bench's operating envelope at 5.8 bar supply"
    scenarios:
      - paper_steps
      - complex_profile
      - abs_sine_2bar_1hz
      - abs_sine_2bar_5hz
      - abs_triangle_2p5bar_2hz
      - abs_square_1p5bar_3hz
      - low_pressure_steps
      - staircase_0p1bar
      - staircase_0p25bar
      - near_supply_panic
      - ramps_slow
      - ramps_fast
