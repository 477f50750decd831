"""The shared base: errors, atomic files, camera matrices, point clouds and pictures (no torch models, no Hydra)."""
