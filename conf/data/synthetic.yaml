# Built-in procedural tabletop RGB-D scenes (the default dataset): generated on the fly,
# deterministic per (seed, split, index), so no files are needed and splits never overlap.
# The settings below follow the measured real-frame statistics (README, "Built-in scenes
# against real frames"; scripts/sensor_statistics.py).
_target_: htmnet.data.synthetic.SyntheticDataModule
image_size: [96, 128]     # (H, W) the scenes are ray-cast at
# how predict.py / eval.py native=true bring a camera frame of another aspect to image_size:
# keep = resize by the short side, no stretching (the scenes are rendered unstretched); stretch
aspect: keep
num_train: 320            # samples per split
num_val: 64
num_test: 128
seed: 0
depth_min: 0.1            # metres; depth outside the range becomes 0 (invalid)
depth_max: 6.0
batch_size: 8
num_workers: ${htmnet.generator_workers:}  # 2 with a CUDA GPU, 0 on a CPU (htmnet.core.workers.generator_workers)
pin_memory: false
# the colour image: raster (the built-in shading) or pathtraced (Mitsuba 3's path tracer on the CPU,
# pip install "htmnet[pathtracing]"; depth and masks stay the ray caster's). A path-traced image takes
# about 1 s at 96x128 and 32 samples per pixel, so each is cached on disk; fill the cache first with
#   python scripts/prerender_pathtraced.py <the run's overrides> --processes 2
colour_renderer: raster
samples_per_pixel: 16
colour_cache: ~/.cache/htmnet/pathtraced
pathtraced_share: 1.0          # with pathtraced: the share of the samples path-traced, the rest raster-shaded (the same scenes)
# Scene options (htmnet.data.synthetic.SceneOptions)
min_objects: 1            # objects resting on the table per scene
max_objects: 10
transparent_prob: 0.5     # per-object material shares; the rest is diffuse. A scene with
specular_prob: 0.2        #   objects always holds at least one transparent or specular one.
shapes: [box, cylinder, sphere, cone, lathe]
shape_weights: [1, 1, 1, 1, 6]   # lathe = glassware, bottles, bowls (surfaces of revolution)
camera_distance: [0.4, 1.4]    # metres from the camera to the table along the optical axis
camera_tilt_deg: [10.0, 50.0]  # angle between the optical axis and the table normal
depth_noise_mm: [1.5, 5.0]     # raw-depth noise sigma at 1 m (grows with depth squared)
hole_blobs: 2.0                # mean number of random hole blobs per raw depth map
lidar_prob: 0.3                # share of scenes seen by a lidar (L515: reads through glass) instead of a stereo pair (D4xx)
gt_from_readings: true         # ground truth = the reading off the glass objects, as real datasets build it (ClearPose)
mild_transparent_prob: 0.0     # share of a stereo pair's transparent objects that are mildly transparent (plastic, thick glass): read on 40-88% of the pixels, 0.5-3 cm behind
# a lidar's glass: its diffuse back-scatter at the lidar's wavelength, log-uniform per object (multipath.py);
# [0.0001, 0.01] reads the table through the glass as the shared L515 frame does (docs/real-frames-round3.md, 7)
lidar_backscatter: [0.003, 0.3]
# profiles of shape lathe (htmnet.data.synthetic.LATHE_KINDS): glassware and bottles, and small labware
# (dish: Petri dishes 1-2 cm tall; tube: test tubes, pipettes, syringe barrels; funnel: lab funnels, and
# round_flask: round-bottom flasks, both off in the default job), as on ClearPose's tables
lathe_kinds: [bottle, wine_glass, tumbler, flask, bowl, jar, dish, tube]
lying_prob: 0.7                # share of the tubes, funnels and round flasks lying on their side on the table (the rest stand)
# the room around the table, and what a stereo pair does not read there (off in the default job;
# docs/real-frames-round3.md, section 8, measures 0.5 / 0.3 / [0.0, 0.5])
side_wall_prob: 0.0            # share of scenes with a wall beside the table (the table against it or short of it)
range_limit_prob: 0.0          # share of scenes whose camera reads nothing beyond a far limit (the shared ClearGrasp D435 frames: 0.95-1.05 m)
range_limit_m: [0.8, 2.5]      #   that limit, metres, uniform
oblique_dropout: [0.0, 0.0]    # a stereo pair's speckled holes on surfaces seen edge-on: share lost there, uniform per scene
oblique_dropout_grain: 1       #   the size in pixels of the clumps they come in (1: pixel by pixel; a block matcher's fail in clumps)
glare_prob: 0.0                # share of scenes with a bright patch of light on the table, wall or floor: a lamp's pool, a lit wall
glare_washout: [0.0, 0.0]      #   share of a stereo pair's readings lost in patches where it outshines the projector, uniform per scene
# how far a transparent object displaces the view behind it (refraction), a fraction of the image width,
# uniform per object: about 0 for thin-walled labware (beakers, dishes), 0.08 for a thick lens-like body
glass_distortion: [0.03, 0.08]
glass_light_rims_prob: 0.0     # share of transparent objects with light outlines and rims (clear labware under a bright ceiling) instead of dark ones
glazed_prob: 0.0               # share of diffuse objects with a clear coat (glazed mugs, fruit, glossy plastic): a sharp highlight and the room mirrored, read as opaque
frosted_prob: 0.0              # share of transparent objects frosted (frosted glass, translucent plastic labware): haze 0.4-0.8 instead of mostly clear
# a factor on the table's colours, log-uniform per scene (1 = the default tables, 0.2-0.9 in value): real
# tables are often far darker than the room they stand in (dark wood, black plastic, dark cloth), where
# clear glass shows lighter than its surroundings (docs/real-frames-round3.md, section 19)
table_albedo_scale: [1.0, 1.0]
