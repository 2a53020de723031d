"""The world: the voxel map (`voxel_map`), the maps and their generators (`maps`), the per-map
tables and their cache (`cache`), the geodesic planner (`planner`, `planner_tables`) and the
sensing queries (`sensing`, `sensing_lidar`, `sensing_los`); `map` is the `pursuit-map` command.
Nothing here knows of the environment, training or evaluation. Import from the modules."""
