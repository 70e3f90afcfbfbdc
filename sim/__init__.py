"""The simulated dual-arm cell: MuJoCo cloth and scene, Pinocchio arms, the SimCell."""
