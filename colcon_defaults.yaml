# Read by `colcon build` run in this directory (colcon-defaults): the repository root is
# the ament_python package airbrake_ros, and colcon's crawl stops at a package, so the
# interface package in msg_defs/ is named as a second base path. Nothing else is crawled
# (.venv/, build/, install/ stay out).
build:
  base-paths: [".", "msg_defs"]
list:
  base-paths: [".", "msg_defs"]
test:
  base-paths: [".", "msg_defs"]
