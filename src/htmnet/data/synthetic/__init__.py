"""Procedural RGB-D tabletop scenes with transparent and specular objects.

The built-in dataset (``data=synthetic``) stands in for TransCG / ClearGrasp / STD where those
cannot be downloaded. Every sample is generated on the fly, deterministically from
``(seed, split, index)``:

* **Geometry.** A pinhole camera looks down at a table plane of random tilt, roll and distance;
  beyond the table's far edge stand a wall and, lower down, the floor, and in some scenes
  (``side_wall_prob``) a wall beside the table, which may stand against it. Objects rest on the
  table (the default job: one to ten), close together or touching: primitives (boxes, cylinders,
  spheres, cones) and, most often, surfaces of revolution from random profiles
  (:class:`LatheProfile`: bottles, wine glasses, tumblers, flasks, bowls, jars, and small labware:
  Petri dishes, tubes, pipettes or syringe barrels and funnels, which may lie on their side; containers
  open at the top with thin walls, a rim, an inner wall and bottom), each glass, metal or an
  opaque distractor. Ground-truth depth is
  exact: analytic ray casting against every primitive and every cone-frustum piece of a
  profile, vectorised over the pixels of the object's screen box.
* **Sensor.** A scene is seen by a stereo pair (D4xx) or, with ``lidar_prob``, a lidar (L515).
  Raw depth is the ground truth with depth-dependent noise (sigma ~ k z^2), 1 mm quantisation,
  stereo-occlusion shadows beside foreground edges (stereo only), dropped pixels on depth
  discontinuities and a few hole blobs; a stereo pair loses readings on surfaces seen edge-on
  (``oblique_dropout``: the speckled holes of a plain wall), pixel by pixel or in clumps
  (``oblique_dropout_grain``), and some cameras read nothing beyond a far limit
  (``range_limit_prob``, ``range_limit_m``). On transparent and specular objects the reading
  fails in the two ways of the paper's Fig. 1, at per-object rates: it is missing (0; most of
  the glass for stereo, little for a lidar) or it reads behind the surface: a stereo pair a
  per-object fraction of the way to the surface behind it along the same ray (table, wall or an
  opaque object), varied smoothly across the object; a lidar on glass the amplitude-weighted mix
  of its returns from the front and back walls and the surface behind (Fresnel reflectance and
  transmission at each pixel's incidence angle, wall thickness, back-scatter, albedo, distance).
  The rates follow the real frames' statistics (``scripts/sensor_statistics.py``). With
  ``gt_from_readings`` the ground truth is built as real datasets build it (ClearPose: the
  objects rendered over the raw depth): the reading wherever there is one off the transparent /
  specular objects.
* **Colour.** Lambert + ambient shading with a random directional light and cast shadows on
  procedural textures (wood, checker, noise, solid). Transparent objects show the scene behind
  them refracted (a normal-dependent displacement, ``glass_distortion``: about none for
  thin-walled labware), tinted and veiled by a per-object haze, with dark outlines and rims or,
  for a share of them (``glass_light_rims_prob``), light ones (clear labware under a bright
  ceiling), and mirror a room whose lamps and windows are brighter than the surfaces they light
  (Fresnel reflectance of three glass faces, highest at the rims), with specular highlights: as
  on real frames, glass reads lighter and greyer than what surrounds it. Specular objects mirror
  the same room. A share of the diffuse objects (``glazed_prob``) wears a clear coat (glazed
  ceramics, fruit, glossy plastic): a sharp highlight and the room mirrored off their surface,
  while the depth camera reads them as opaque. Some scenes (``glare_prob``) add a patch of light
  on the table, wall or floor behind the objects, from a soft sheen to a saturated blaze (a
  lamp's pool of light, a lit wall): on real frames that is the other thing that is light and
  grey; with ``glare_washout`` a stereo pair loses readings in patches where the glare outshines
  its pattern. With ``table_albedo_scale`` the table's colours are darkened by a factor drawn
  per scene (dark wood, black plastic, dark cloth under a lit room: glass on them reads lighter than
  the table, as on the real frames). A camera response follows (lens blur, exposure, white balance, noise, gamma, JPEG
  for half of the frames). The colour image therefore carries a real cue of where the objects
  are and of their shape.

The sample follows :mod:`htmnet.data.sample`; ``mask`` marks the visible transparent and
specular pixels.

The package, one file per concept: :mod:`~htmnet.data.synthetic.geometry` (exact ray / shape
intersections, lathe profiles), :mod:`~htmnet.data.synthetic.scene` (objects, scene options,
sampling), :mod:`~htmnet.data.synthetic.casting` (ray casting a whole scene),
:mod:`~htmnet.data.synthetic.shading` (materials, textures, light, camera response),
:mod:`~htmnet.data.synthetic.sensor` (what the depth camera reads),
:mod:`~htmnet.data.synthetic.multipath` (a lidar's reading on glass: the mix of its returns) and
:mod:`~htmnet.data.synthetic.dataset` (the dataset and its DataModule).
"""
from htmnet.data.synthetic.dataset import SPLIT_IDS, SyntheticDataModule, SyntheticTabletopDataset, render_sample
from htmnet.data.synthetic.geometry import LATHE_KINDS, LatheProfile
from htmnet.data.synthetic.scene import (
    MATERIALS,
    SHAPES,
    TABLE_TEXTURES,
    SceneOptions,
    TabletopObject,
    TabletopScene,
    sample_scene,
)

__all__ = [
    "LATHE_KINDS",
    "MATERIALS",
    "SHAPES",
    "SPLIT_IDS",
    "TABLE_TEXTURES",
    "LatheProfile",
    "SceneOptions",
    "SyntheticDataModule",
    "SyntheticTabletopDataset",
    "TabletopObject",
    "TabletopScene",
    "render_sample",
    "sample_scene",
]
