"""Layer 2, world: the traffic scene (highway-env, live or replayed from a scene bank) and the
rotated-box geometry every later layer measures with. Imports only the layers below (config, scenarios)."""
