"""The robot on the vehicle: the ``RobotLink`` protocol and the simulated robot
(``link``), the robot protocol's client (``client``) and its reference server
(``server``). A new robot driver goes here."""
