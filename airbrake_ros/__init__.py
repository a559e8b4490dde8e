"""airbrake_ros: a ROS 2 Jazzy test bench for a commercial-vehicle air brake valve.

Implements Hu, Li and Deng, "Gain-Scheduled Model Predictive Control for a Commercial
Vehicle Air Brake System", Processes 2021, 9, 899. The folders are the layers, top to
bottom (a layer imports only the layers below it; ``.importlinter`` enforces it):
``cli`` -> ``runner`` -> ``analysis`` -> ``nodes`` -> ``ros`` -> ``can`` | ``bag`` ->
``system`` -> ``core`` | ``interface``.
"""

__version__ = "0.2.0"
