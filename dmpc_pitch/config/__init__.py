"""ROS-free configuration layer: what every node is, its parameters, their files, the builders.

- ``kinds``: the one table of node kinds (executable, module, role);
- ``schema``: which described parameters each node has, their validation (``validate``);
- ``sources``: parameters files and ``-p`` arguments with the precedence ROS 2 applies;
- ``scenario``: the offline loop's description (``Scenario``);
- ``build``: a configuration -> a control law, a configuration -> a ``Scenario``;
- ``generate``: the YAML files in ``config/`` and the table of docs/parameters.md.

Nothing here imports rclpy: the launcher, the offline simulator, the re-run, the docs
generator and the tests use it without ROS; the nodes use it through ``nodes.ros_params``.
"""
