"""Environment families: how a kind of place looks and how its roads are laid out.

Families differ strongly in appearance (road, ground, marking and obstacle colours, textures, light) and
moderately in geometry (road width, turn radii, segment mix, obstacle shapes and density). Every family
holds every kind of challenge (straights, left and right turns, obstacles), in different proportions.

Roles: ``private`` families are where the robots live, ``heldout`` is never trained on (the test family:
driven only for the reported tables), ``validation`` is never trained on either and is driven only to make
design choices, ``cloud`` families exist only to widen the appearance variety of the cloud's scene database.
"""

from __future__ import annotations

from sim.errors import check_name
from sim.family_types import Family, Layout, Look

_FAMILIES: tuple[Family, ...] = (
    Family(
        "town",
        "private",
        "grey asphalt between concrete pavements and buildings; tight turns; parked cars and pedestrians",
        Look(
            road=(92, 92, 96),
            road_noise=0.10,
            ground=(178, 176, 170),
            ground_noise=0.06,
            marking=(240, 240, 240),
            centre_marking=(240, 240, 240),
            curb=(205, 205, 200),
            buildings=((150, 90, 70), (120, 120, 135), (190, 170, 140), (90, 100, 120)),
            trees=((60, 110, 50),),
            boxes=((150, 110, 60), (60, 90, 160)),
            cars=((180, 30, 30), (30, 60, 170), (210, 210, 215), (40, 40, 40)),
            light_direction=(0.3, 0.5, 1.0),
            light_ambient=0.6,
            light_diffuse=0.45,
        ),
        Layout(
            road_width=7.0,
            straight_length=(30, 75),
            turn_radius=(12, 22),
            turn_angle=(60, 90),
            segment_weights=(0.45, 0.3, 0.25),
            obstacle_probability=0.8,
            obstacle_kinds={"parked_car": 0.45, "pedestrian": 0.3, "box": 0.15, "cone": 0.1},
            roadside_per_100m=2.0,
            buildings_per_100m=6.0,
            trees_per_100m=1.0,
        ),
    ),
    Family(
        "rural",
        "private",
        "narrow dark lane through green fields and trees; medium bends; hay bales and cones",
        Look(
            road=(70, 68, 64),
            road_noise=0.18,
            ground=(86, 140, 60),
            ground_noise=0.20,
            marking=(230, 230, 220),
            centre_marking=(235, 200, 40),
            curb=(120, 110, 90),
            buildings=((150, 60, 40),),
            trees=((40, 100, 35), (70, 120, 40), (30, 80, 30)),
            boxes=((200, 170, 80), (170, 140, 60)),
            cars=((90, 120, 60), (160, 160, 160)),
            light_direction=(-0.5, 0.2, 1.0),
            light_ambient=0.55,
            light_diffuse=0.55,
        ),
        Layout(
            road_width=6.0,
            straight_length=(30, 90),
            turn_radius=(18, 40),
            turn_angle=(30, 90),
            segment_weights=(0.35, 0.35, 0.3),
            obstacle_probability=0.65,
            obstacle_kinds={"box": 0.5, "cone": 0.3, "parked_car": 0.1, "pedestrian": 0.1},
            roadside_per_100m=1.0,
            buildings_per_100m=0.5,
            trees_per_100m=7.0,
        ),
    ),
    Family(
        "highway",
        "private",
        "wide new asphalt across sandy plains; long straights and wide curves; stalled vehicles and cones",
        Look(
            road=(48, 50, 54),
            road_noise=0.05,
            ground=(196, 170, 120),
            ground_noise=0.10,
            marking=(250, 250, 250),
            centre_marking=(250, 250, 250),
            curb=(160, 160, 160),
            buildings=((200, 200, 200),),
            trees=((110, 130, 60),),
            boxes=((240, 120, 20),),
            cars=((240, 240, 240), (20, 20, 20), (200, 160, 20), (30, 90, 60)),
            light_direction=(0.1, -0.4, 1.0),
            light_ambient=0.7,
            light_diffuse=0.4,
        ),
        Layout(
            road_width=9.0,
            straight_length=(50, 130),
            turn_radius=(40, 80),
            turn_angle=(25, 70),
            segment_weights=(0.55, 0.22, 0.23),
            obstacle_probability=0.7,
            obstacle_kinds={"parked_car": 0.5, "cone": 0.35, "box": 0.15},
            roadside_per_100m=0.8,
            buildings_per_100m=0.3,
            trees_per_100m=0.8,
        ),
    ),
    Family(
        "neighborhood",
        "heldout",
        "red-brown paving between lawns and painted houses, evening light; mixed bends; children and bins",
        Look(
            road=(120, 72, 58),
            road_noise=0.22,
            ground=(52, 96, 72),
            ground_noise=0.15,
            marking=(250, 250, 235),
            centre_marking=(250, 220, 90),
            curb=(230, 225, 210),
            buildings=((220, 200, 120), (120, 160, 190), (200, 120, 140), (240, 240, 230)),
            trees=((30, 90, 60), (90, 120, 30)),
            boxes=((40, 120, 50), (60, 60, 70)),
            cars=((120, 20, 100), (20, 140, 160), (230, 200, 40)),
            light_direction=(-0.8, -0.6, 0.6),
            light_ambient=0.5,
            light_diffuse=0.5,
        ),
        Layout(
            road_width=6.5,
            straight_length=(25, 80),
            turn_radius=(14, 35),
            turn_angle=(40, 90),
            segment_weights=(0.4, 0.3, 0.3),
            obstacle_probability=0.7,
            obstacle_kinds={"pedestrian": 0.35, "box": 0.3, "parked_car": 0.25, "cone": 0.1},
            roadside_per_100m=1.5,
            buildings_per_100m=3.5,
            trees_per_100m=3.0,
        ),
    ),
    Family(
        "suburb",
        "validation",
        "dark tarmac between hedges and gravel verges, overcast morning; wheelie bins, cyclists and parked vans",
        Look(
            road=(62, 66, 74),
            road_noise=0.16,
            ground=(150, 138, 112),
            ground_noise=0.2,
            marking=(235, 235, 235),
            centre_marking=(235, 235, 235),
            curb=(160, 150, 140),
            buildings=((200, 180, 160), (160, 70, 60), (110, 120, 110)),
            trees=((40, 80, 40), (70, 100, 50)),
            boxes=((30, 90, 40), (120, 120, 130)),
            cars=((240, 240, 240), (60, 60, 150), (150, 30, 30)),
            light_direction=(0.3, -0.8, 0.7),
            light_ambient=0.55,
            light_diffuse=0.35,
        ),
        Layout(
            road_width=7.0,
            straight_length=(25, 90),
            turn_radius=(16, 40),
            turn_angle=(40, 90),
            segment_weights=(0.4, 0.3, 0.3),
            obstacle_probability=0.7,
            obstacle_kinds={"pedestrian": 0.3, "parked_car": 0.3, "box": 0.25, "cone": 0.15},
            roadside_per_100m=1.2,
            buildings_per_100m=2.0,
            trees_per_100m=2.5,
        ),
    ),
    Family(
        "industrial",
        "cloud",
        "pale concrete road between warehouses, flat noon light; pallets and vans",
        Look(
            road=(150, 150, 145),
            road_noise=0.08,
            ground=(110, 105, 100),
            ground_noise=0.12,
            marking=(250, 220, 0),
            centre_marking=(250, 220, 0),
            curb=(90, 90, 90),
            buildings=((90, 110, 130), (140, 80, 60), (170, 170, 160)),
            trees=((70, 90, 50),),
            boxes=((180, 130, 70), (50, 50, 160)),
            cars=((250, 250, 250), (200, 60, 20)),
            light_direction=(0.0, 0.1, 1.0),
            light_ambient=0.75,
            light_diffuse=0.3,
        ),
        Layout(
            road_width=8.0,
            straight_length=(30, 100),
            turn_radius=(15, 45),
            turn_angle=(45, 90),
            segment_weights=(0.5, 0.25, 0.25),
            obstacle_probability=0.7,
            obstacle_kinds={"box": 0.5, "parked_car": 0.3, "cone": 0.2},
            roadside_per_100m=2.0,
            buildings_per_100m=4.0,
            trees_per_100m=0.3,
        ),
    ),
    Family(
        "coast",
        "cloud",
        "sun-bleached grey road over white sand with palms, low sun; beach-goers and cones",
        Look(
            road=(128, 128, 120),
            road_noise=0.12,
            ground=(232, 222, 190),
            ground_noise=0.08,
            marking=(255, 255, 255),
            centre_marking=(255, 140, 0),
            curb=(200, 80, 60),
            buildings=((250, 250, 250), (100, 180, 200)),
            trees=((50, 140, 70), (20, 110, 60)),
            boxes=((30, 130, 200), (220, 60, 60)),
            cars=((250, 200, 200), (40, 160, 210)),
            light_direction=(0.9, 0.1, 0.5),
            light_ambient=0.65,
            light_diffuse=0.5,
        ),
        Layout(
            road_width=7.0,
            straight_length=(30, 100),
            turn_radius=(20, 50),
            turn_angle=(30, 80),
            segment_weights=(0.4, 0.3, 0.3),
            obstacle_probability=0.6,
            obstacle_kinds={"pedestrian": 0.4, "cone": 0.3, "box": 0.2, "parked_car": 0.1},
            roadside_per_100m=1.5,
            buildings_per_100m=1.0,
            trees_per_100m=3.0,
        ),
    ),
)

FAMILIES: dict[str, Family] = {f.name: f for f in _FAMILIES}
FAMILY_NAMES: tuple[str, ...] = tuple(FAMILIES)
PRIVATE_FAMILIES: tuple[str, ...] = tuple(f.name for f in _FAMILIES if f.role == "private")
HELDOUT_FAMILIES: tuple[str, ...] = tuple(f.name for f in _FAMILIES if f.role == "heldout")
VALIDATION_FAMILIES: tuple[str, ...] = tuple(f.name for f in _FAMILIES if f.role == "validation")
# families that no robot and no cloud scene may come from: evaluation only
UNSEEN_FAMILIES: tuple[str, ...] = HELDOUT_FAMILIES + VALIDATION_FAMILIES
CLOUD_FAMILIES: tuple[str, ...] = tuple(f.name for f in _FAMILIES if f.name not in UNSEEN_FAMILIES)
OBSTACLE_KINDS: tuple[str, ...] = ("box", "parked_car", "pedestrian", "cone")


def family_get(name: str) -> Family:
    """The family called ``name``: a named one, or ``draw:<seed>``, a world drawn from the prior
    (sim.prior); an unknown name raises an error listing the valid ones."""
    if isinstance(name, str) and name.startswith("draw:"):
        from sim.prior import family_draw  # noqa: PLC0415 (the prior imports this module)

        return family_draw(name)
    return FAMILIES[check_name("family", name, (*FAMILY_NAMES, "draw:<seed>"))]


def family_slug(name: str) -> str:
    """``name`` as a file-name part: ``draw:123`` -> ``draw-123``; named families are their own slug."""
    return name.replace(":", "-")


def family_unseen(name: str) -> str | None:
    """Why no robot may live in ``name`` and the cloud's scenes may never hold it (its role: held-out,
    validation, a draw of the validation, test or reserve range), or None where they may."""
    fam = family_get(name)
    if name.startswith("draw:"):
        return f"a draw of the {fam.role} range" if fam.role in ("validation", "test", "reserve") else None
    if fam.role in ("heldout", "validation"):
        return f"the {'held-out' if fam.role == 'heldout' else 'validation'} family"
    return None
