# rosdep keys package.xml uses that ros/rosdistro's rosdep/python.yaml did not define when they
# were added (its copy read then has casadi-pip, python3-matplotlib, python3-numba, python3-numpy,
# python3-scipy, python3-yaml, but no key for python-control, mcap, rosbags or foxglove-sdk).
# Pip keys, named as rosdistro names its own (python3-NAME-pip). To use them:
#   echo "yaml file://$PWD/rosdep/pendulum_ros.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-pendulum-ros.list
#   rosdep update && rosdep install --from-paths . --ignore-src -y
python3-control-pip:
  debian:
    pip:
      packages: [control]
  ubuntu:
    pip:
      packages: [control]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
