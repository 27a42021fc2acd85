//! Grasp trials in rapier.
