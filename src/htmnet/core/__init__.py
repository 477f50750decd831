"""The shared base: errors, atomic files, devices, camera matrices, point clouds, pictures, and the
one checkpoint loader (core/checkpoint.py: the only module here that builds a network from a stored
config, through Hydra's instantiate)."""
