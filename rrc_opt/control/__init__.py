"""Control: motion primitives and the episode loop in MuJoCo."""
