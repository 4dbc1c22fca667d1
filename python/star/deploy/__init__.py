"""Running trained actors: the runtime loop (selector, load, infer, PD servo), the pool
policy, physics evaluation and rendering."""
