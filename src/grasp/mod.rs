//! Grasp detection for the Taurus gripper (Alg. 2, Section III-C).
