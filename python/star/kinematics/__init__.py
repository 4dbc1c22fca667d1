"""The robots (MJCF, joint limits, batched FK), the task space and its sectors, numerical IK."""
