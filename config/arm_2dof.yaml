# Two-joint arm of CompAct-VSA joints in the vertical plane: the links of
# vsj_sim_ros/arm.py (ArmParams.from_yaml reads this file). Each joint's motor and stiffness
# motor are Table I's (plant.*'s motor fields, config/compact_vsa.yaml).
# Usage: vsj-sim --ros-args --params-file config/arm_2dof.yaml [-p mode:=lockstep]
vsj_sim:
  ros__parameters:
    joints: 2
    links:
      m: [2.0, 1.0]           # [kg] link masses
      l: [0.4, 0.3]           # [m] link lengths (joint 1 to joint 2, joint 2 to the tip)
      lc: [0.2, 0.15]         # [m] joint i to the centre of mass of link i
      I: [0.027, 0.0075]      # [kg m^2] inertia of link i about its centre of mass
      C: [0.0, 0.0]           # [Nm s/rad] link friction
    gravity: 9.81             # [m/s^2]
    payload_mass: 0.0         # [kg] point mass at the tip of link 2
    # x(0) per joint (q, dq, theta, dtheta, theta_k, dtheta_k): at rest in the gravity
    # equilibrium at q = (1.0, 0.5) rad, theta_k = 2.15 rad (arm.ARM_INITIAL_STATE).
    initial_state: [1.0, 0.0, 1.0475346709832885, 0.0, 2.15, 0.0,
                    0.5, 0.0, 0.5086440574204201, 0.0, 2.15, 0.0]
