"""Training actors: the reach environments, the actor, PPO (Algorithm 2), the FK trainer,
the partition search (Algorithm 1), transfer between sectors and arm families, and the
`star train` options."""
