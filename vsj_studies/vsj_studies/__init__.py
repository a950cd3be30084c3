"""Studies of the PPC on the CompAct-VSA model, without ROS: the closed loop (`closed_loop`),
N loops at once (`batch`), and the rate study, tuner, Monte Carlo and benchmark built on it."""
