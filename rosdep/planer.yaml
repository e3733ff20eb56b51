# rosdep keys of the project's PyPI-only dependencies (not in rosdistro's rosdep/python.yaml). Register once:
#   echo "yaml file://$PWD/rosdep/planer.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/10-planer.list
#   rosdep update && rosdep install --from-paths src --ignore-src -y
# rosdep installs these with pip, unpinned; the project's venv (tools/bootstrap.sh) takes the pinned versions
# of tools/requirements-sci-rosinstall.lock whatever rosdep installed.
python3-control-pip:
  debian:
    pip:
      packages: [control]
  ubuntu:
    pip:
      packages: [control]
python3-emd-signal-pip:
  debian:
    pip:
      packages: [EMD-signal]
  ubuntu:
    pip:
      packages: [EMD-signal]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
