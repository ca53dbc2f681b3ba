"""ROS 1 integration: a PyBullet simulator node and a node that hosts optas planners and controllers.

Nothing here is imported by ``import optas``. The nodes need ROS 1's Python
packages (``rospy``, ``sensor_msgs``, ``std_srvs``; on Debian
``apt-get install python3-rospy python3-roslaunch python3-sensor-msgs
python3-std-srvs``) and PyBullet for the simulator.

Modules:

- :mod:`optas.ros.simulator` — ``python -m optas.ros.simulator``: PyBullet
  loading a URDF, publishing ``joint_states``, taking ``joint_commands``.
- :mod:`optas.ros.host` — ``python -m optas.ros.host``: loads a
  :class:`optas.templates.ROSController` or :class:`~optas.templates.ROSPlanner`
  through the ``~load`` service, unloads it through ``~unload``.
- :mod:`optas.ros.allowlist` — what the host may load, set by its operator at start-up.
- :mod:`optas.ros.limits` — bounds on the configuration files and messages the nodes take from the graph.
- :mod:`optas.ros.client` — Python and command-line client of the host.
- :mod:`optas.ros.figure_eight` — a differential-IK controller tracing a figure of eight.
- :mod:`optas.ros.demo` — ``optas ros-demo``: all of the above on one roscore.
"""
