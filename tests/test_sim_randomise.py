"""Domain randomisation: the same building with randomised looks keeps its doors and boxes;
patterns, photo textures, distractors, tinted lights and composites are real pixels."""
import json
import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("LP_NUM_THREADS", "1")

import numpy as np
import pytest
from PIL import Image

from sim.camera import PinholeCamera, Pose
from sim.dataset import CaptureConfig, capture_building
from sim.randomise import PATTERNS, Look, Randomisation, composite, pattern
from sim.render import SceneRenderer
from sim.scene import build_scene
from tests.test_sim_cli import SMALL, doorqual
from tests.test_sim_render import row_of_rooms

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("photos")
    rng = np.random.default_rng(0)
    for k in range(3):   # "photos": smooth colour fields with texture, no doors
        base = rng.integers(0, 255, (6, 8, 3)).astype(np.uint8)
        Image.fromarray(base).resize((160, 120), Image.BICUBIC).save(folder / f"p{k}.jpg")
    return folder


@pytest.mark.parametrize("kind", PATTERNS)
def test_each_pattern_is_a_textured_image(kind):
    image = pattern(kind, np.random.default_rng(1))
    assert image.shape == (128, 128, 3) and image.dtype == np.uint8 and image.std() > 5


def render_with(look, building, pose, angles):
    renderer = SceneRenderer(build_scene(building, look), PinholeCamera())
    try:
        renderer.set_doors(np.asarray(angles, dtype=float))
        return renderer.render(pose)
    finally:
        renderer.close()


def test_a_randomised_look_changes_the_pixels_not_the_doors(photos):
    building = row_of_rooms(2, doors=[(1, 1.5, 2.4, 1)])
    pose = Pose(1.5, 1.95, 0.0, 0.7)
    plain, plain_views = render_with(None, building, pose, [0.0])
    looks = [Look(Randomisation(photos=str(photos), photo_share=0.5, pattern_share=0.5, distractors=(0, 0)),
                  np.random.default_rng(seed)) for seed in range(3)]
    for look in looks:
        rgb, views = render_with(look, building, pose, [0.0])
        assert [v.box for v in views] == [v.box for v in plain_views]   # same door, same box
        assert np.abs(rgb.astype(int) - plain).mean() > 10              # another look
    assert any(look.assets for look in looks)                           # textures were made


def test_tinted_lights_and_distractors_are_in_the_scene():
    building = row_of_rooms(2, doors=[(1, 1.5, 2.4, 1)])
    look = Look(Randomisation(distractors=(4, 4), light_tint=1.0), np.random.default_rng(2))
    scene = build_scene(building, look)
    names = [scene.model.geom(g).name for g in range(scene.model.ngeom)]
    assert sum(n.startswith("distractor") for n in names) == 8          # 4 in each of 2 rooms
    assert len({tuple(np.round(c, 3)) for c in scene.model.light_diffuse}) > 1


def test_composite_pastes_the_doors_onto_the_photo():
    rgb = np.full((40, 60, 3), 200, np.uint8)
    mask = np.zeros((40, 60), bool)
    mask[5:35, 20:30] = True
    photo = np.zeros((30, 40, 3), np.uint8)
    out = composite(rgb, mask, photo, np.random.default_rng(0))
    assert (out[10:30, 23:27] > 150).all()          # the door stays
    assert (out[:, :10] < 50).all()                 # the rest is the photo


def test_capture_with_randomisation_keeps_the_boxes_and_opens_doors_from_20_degrees(photos, tmp_path):
    building = row_of_rooms(2, doors=[(1, 0.6, 1.5, 1), (1, 2.5, 3.4, 1)])
    config = CaptureConfig(camera=PinholeCamera(), spacing=1.5, heights=(0.7,), keep_empty=0.0,
                           randomise=Randomisation(photos=str(photos), composite_share=1.0))
    summary = capture_building(building, tmp_path, config, (3,))
    coco = json.loads((tmp_path / "annotations.json").read_text())
    assert summary["boxes"] > 0 and coco["info"]["config"]["randomise"]["composite_share"] == 1.0
    angles = [a for image in coco["images"] for a in image["door_states"].values() if a > 0]
    assert all(20.0 <= a <= 110.0 for a in angles)


def test_cli_randomise_with_photos_and_its_errors(photos, tmp_path):
    run = doorqual("simulate", "--out", str(tmp_path / "dr"), *SMALL, "--randomise", "--photos", str(photos),
                   "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["images"] > 0
    bad = doorqual("simulate", "--out", str(tmp_path / "x"), *SMALL, "--photos", str(photos))
    assert bad.returncode == 2 and "--randomise" in bad.stderr
    missing = doorqual("simulate", "--out", str(tmp_path / "y"), *SMALL, "--randomise", "--photos",
                       str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "not a folder" in missing.stderr


def test_cli_randomise_fields_change_the_look_and_bad_ones_are_one_line(photos, tmp_path):
    # Composites alone: no textures, colours, tints or distractors.
    only = {"composite_share": 1, "photo_share": 0, "pattern_share": 0, "any_colour_share": 0,
            "distractors": [0, 0], "light_tint": 0, "light_gain": [1, 1], "open_angles": [60, 110]}
    run = doorqual("simulate", "--out", str(tmp_path / "c"), *SMALL, "--randomise", json.dumps(only),
                   "--photos", str(photos), "--json")
    assert run.returncode == 0, run.stderr
    [annotations] = (tmp_path / "c").glob("*/annotations.json")
    written = json.loads(annotations.read_text())["info"]["config"]["randomise"]
    assert written["composite_share"] == 1.0 and written["distractors"] == [0, 0]
    assert written["open_angles"] == [60.0, 110.0] and written["photos"] == str(photos.resolve())
    for text, says in (('{"composite": 0.3}', "unknown randomisation fields ['composite']"),
                       ('{"distractors": 3}', "distractors is a range: give two numbers"),
                       ('{"light_tint": "red"}', "light_tint is a number"),
                       ("0.3", "is not a JSON object")):
        bad = doorqual("simulate", "--out", str(tmp_path / "bad"), *SMALL, "--randomise", text)
        assert bad.returncode == 2 and says in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
        assert not (tmp_path / "bad").exists()
