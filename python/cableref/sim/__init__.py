"""The simulated cell: rendered camera, true robot, servers."""
