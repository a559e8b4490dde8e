"""rosbag2 (Jazzy) MCAP bags without rosbag2 and without rclpy: ``layout`` (what a bag
directory holds and its ``metadata.yaml``, defined once), ``writer`` (crash-safe
recording, splitting, storage failures), ``recover`` (closing a bag a killed recorder left
open), ``reader`` (reading and checking bags, via ``rosbags``), ``qos`` (offered QoS
profiles in rosbag2's stored form and rosbag2's rules for choosing a recorder's and a
player's QoS), ``msgdef`` (``.msg`` definitions and type hashes of the schemas).

May import ``system`` and ``core``; never rclpy (the rclpy profiles are
``ros.bag_qos``).
"""
