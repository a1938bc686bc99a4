"""The truth plant: the MJCF model, the MuJoCo <-> 16-state map, sensors, disturbances and
references. Controllers never import this package."""
