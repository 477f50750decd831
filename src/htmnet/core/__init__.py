"""The shared base, importing no other wing of htmnet: errors, atomic files, devices, precision,
loader workers, camera matrices, point clouds, pictures."""
