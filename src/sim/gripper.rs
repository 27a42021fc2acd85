//! The Taurus two-finger gripper model.
