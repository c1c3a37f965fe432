"""Domain randomisation: looks far beyond a plausible building, so that what a detector learns
from renders is the door's shape and not the renderer's palette.

A `Randomisation` (plain data, part of the capture config) says how much; a `Look` is one
building's draw of it, used by the scene writer for every surface it paints:

- surfaces (walls, door panels, floor, furniture) get a crop of a real photo, a procedural
  pattern (value noise, wood grain, tiles, stripes, checks) or any colour at all;
- floating shapes of random size and colour hang in the rooms (distractors that occlude doors);
- lights take tinted colours and a wider range of intensities;
- some views have their doors pasted onto a real photo (`composite`), the boundary blurred by a
  random amount so the paste edge is not a cue.

The photos must show no door (their doors would be unlabelled): `doorqual prepare-real` writes
such a folder. Everything is drawn from a generator the caller seeds, so a seed fixes the look.
"""
from __future__ import annotations

import colorsys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.errors import SimError

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")
PATTERNS = ("noise", "grain", "tiles", "stripes", "checks")
TEXTURE_SIZE = 128


@dataclass(frozen=True)
class Randomisation:
    photos: str | None = None             # folder of door-free photos (textures, composite backgrounds)
    photo_share: float = 0.4              # surfaces with a photo crop (when photos are given)
    pattern_share: float = 0.3            # surfaces with a procedural pattern
    any_colour_share: float = 0.6         # other surfaces: a colour from anywhere instead of the palette
    distractors: tuple[int, int] = (0, 5)  # floating shapes per space
    light_tint: float = 0.35              # most saturation of a light's colour
    light_gain: tuple[float, float] = (0.5, 1.5)
    composite_share: float = 0.15         # views whose doors are pasted onto a photo
    open_angles: tuple[float, float] = (20.0, 110.0)  # doors open from ajar-but-passable to wide

    @classmethod
    def from_dict(cls, data: dict) -> "Randomisation":
        """A randomisation from its fields (lists for the ranges); SimError names an unknown
        field or a value of the wrong kind."""
        fields = cls.__dataclass_fields__
        unknown = sorted(set(data) - set(fields))
        if unknown:
            raise SimError(f"unknown randomisation fields {unknown}; known: {sorted(set(fields) - {'photos'})}")
        made = {}
        for name, value in data.items():
            default = getattr(cls, name)
            if isinstance(default, tuple):
                if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
                    raise SimError(f"{name} is a range: give two numbers, e.g. {list(default)}")
                value = tuple(type(default[0])(v) for v in value)
            elif isinstance(default, float):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise SimError(f"{name} is a number, e.g. {default}; got {value!r}")
                value = float(value)
            made[name] = value
        return cls(**made)

    def photo_files(self) -> list[Path]:
        if not self.photos:
            return []
        folder = Path(self.photos)
        if not folder.is_dir():
            raise SimError(f"--photos {folder} is not a folder; give a folder of door-free photos "
                           "(doorqual prepare-real writes one as backgrounds/)")
        files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in PHOTO_SUFFIXES)
        if not files:
            raise SimError(f"--photos {folder} holds no JPEG or PNG photos")
        return files


def read_photo(path: Path, longest: int = 320) -> np.ndarray:
    """RGB uint8, the longer side at most `longest`."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise SimError(f"{path} does not decode as an image; remove it from the photo folder")
    scale = longest / max(image.shape[:2])
    if scale < 1:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def any_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    h, s, v = rng.random(), rng.uniform(0.0, 0.9), rng.uniform(0.08, 1.0)
    return tuple(round(c, 3) for c in colorsys.hsv_to_rgb(h, s, v))  # type: ignore[return-value]


def pattern(kind: str, rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A procedural texture, RGB uint8 [size, size, 3], in two random colours."""
    a, b = (np.array(any_colour(rng), np.float32) for _ in range(2))
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if kind == "noise":       # value noise, several octaves
        t = np.zeros((size, size), np.float32)
        for octave in range(1, 5):
            cells = 2 ** octave + 1
            grid = rng.random((cells, cells)).astype(np.float32)
            t += cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC) / octave
        t = (t - t.min()) / max(float(np.ptp(t)), 1e-6)
    elif kind == "grain":     # wood: rings bent by low-frequency noise
        bend = cv2.resize(rng.random((5, 5)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
        t = 0.5 + 0.5 * np.sin((x * rng.uniform(8, 30) + bend * rng.uniform(2, 8)) * 2 * np.pi)
    elif kind == "tiles":     # tiles with grout lines and per-tile shade
        n = int(rng.integers(2, 8))
        shade = rng.uniform(0.6, 1.0, (n, n)).astype(np.float32)
        t = cv2.resize(shade, (size, size), interpolation=cv2.INTER_NEAREST)
        grout = ((x * n) % 1 < 0.06) | ((y * n) % 1 < 0.06)
        t[grout] = 0.0
    elif kind == "stripes":
        t = ((x if rng.random() < 0.5 else y) * rng.uniform(3, 16) % 1 < rng.uniform(0.2, 0.8)).astype(np.float32)
    elif kind == "checks":
        n = rng.uniform(2, 10)
        t = (((x * n).astype(int) + (y * n).astype(int)) % 2).astype(np.float32)
    else:
        raise SimError(f"unknown pattern {kind!r}; one of {PATTERNS}")
    rgb = a[None, None] * t[..., None] + b[None, None] * (1 - t[..., None])
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def photo_crop(photo: np.ndarray, rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A random square crop of a photo (a quarter to all of its shorter side), size x size."""
    h, w = photo.shape[:2]
    side = int(min(h, w) * rng.uniform(0.25, 1.0))
    y, x = int(rng.integers(0, h - side + 1)), int(rng.integers(0, w - side + 1))
    return cv2.resize(photo[y:y + side, x:x + side], (size, size), interpolation=cv2.INTER_AREA)


class Look:
    """One building's draw of a `Randomisation`: textures per surface, distractors, light tint."""

    def __init__(self, randomisation: Randomisation, rng: np.random.Generator):
        self.r = randomisation
        self.rng = rng
        files = randomisation.photo_files()
        # A building uses a handful of photos, read once.
        picked = rng.choice(len(files), min(len(files), 8), replace=False) if files else []
        self.photos = [read_photo(files[int(k)]) for k in picked]
        self.assets: dict[str, bytes] = {}
        self._surfaces: dict[str, dict] = {}

    def surface(self, asset: ET.Element, key: str, rgb) -> dict:
        """Box attributes for surface `key` (one draw per key, so a building's doors of one
        model stay alike): {"rgb": colour} or {"material": name} with its texture added to `asset`."""
        if key in self._surfaces:
            return self._surfaces[key]
        rng = self.rng
        u = rng.random()
        image = None
        if self.photos and u < self.r.photo_share:
            image = photo_crop(self.photos[int(rng.integers(len(self.photos)))], rng)
        elif u < self.r.photo_share + self.r.pattern_share:
            image = pattern(PATTERNS[int(rng.integers(len(PATTERNS)))], rng)
        if image is None:
            colour = any_colour(rng) if rng.random() < self.r.any_colour_share else tuple(rgb)
            attrs = {"rgb": colour}
        else:
            name = f"look_{key}"
            ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            if not ok:
                raise SimError("OpenCV could not encode a texture")
            self.assets[f"{name}.png"] = png.tobytes()
            ET.SubElement(asset, "texture", name=name, type="2d", file=f"{name}.png")
            # texuniform false maps the texture once per face: a photo is not smeared along a wall.
            ET.SubElement(asset, "material", name=name, texture=name, texuniform="false",
                          texrepeat="1 1", specular=f"{rng.uniform(0, 0.4):.2f}",
                          shininess=f"{rng.uniform(0, 0.6):.2f}")
            attrs = {"material": name}
        self._surfaces[key] = attrs
        return attrs

    def light_colour(self, rgb) -> tuple[float, float, float]:
        h, s = self.rng.random(), self.rng.uniform(0, self.r.light_tint)
        tint = np.array(colorsys.hsv_to_rgb(h, s, 1.0))
        return tuple(float(c) for c in np.clip(np.asarray(rgb) * tint * self.rng.uniform(*self.r.light_gain), 0, 1))

    def distractors(self, bounds: tuple[float, float, float, float], ceiling: float) -> list[dict]:
        """Floating shapes in a space: MJCF geom attributes (type, pos, size, rgba)."""
        x0, y0, x1, y1 = bounds
        shapes = []
        for _ in range(int(self.rng.integers(self.r.distractors[0], self.r.distractors[1] + 1))):
            kind = str(self.rng.choice(["box", "sphere", "cylinder", "capsule"]))
            size = self.rng.uniform(0.05, 0.3, 3)
            # Above the occupancy grid's 1 m cross-sections, so the map and poses do not change.
            pos = (self.rng.uniform(x0, x1), self.rng.uniform(y0, y1), self.rng.uniform(1.15, max(1.2, ceiling - 0.3)))
            shapes.append({"type": kind, "pos": pos, "size": size if kind == "box" else size[:2],
                           "rgb": any_colour(self.rng), "euler": self.rng.uniform(-np.pi, np.pi, 3)})
        return shapes


def composite(rgb: np.ndarray, door_mask: np.ndarray, photo: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The rendered doors (`door_mask` [H, W] bool: frames, panels, doorways) pasted onto a real
    photo cropped to the image's shape; the mask's edge is blurred by a random amount."""
    h, w = rgb.shape[:2]
    ph, pw = photo.shape[:2]
    scale = max(h / ph, w / pw) * rng.uniform(1.0, 1.5)
    big = cv2.resize(photo, (max(w, int(pw * scale + 1)), max(h, int(ph * scale + 1))))
    y, x = int(rng.integers(0, big.shape[0] - h + 1)), int(rng.integers(0, big.shape[1] - w + 1))
    background = big[y:y + h, x:x + w].astype(np.float32)
    alpha = door_mask.astype(np.float32)
    sigma = rng.uniform(0.0, 2.0)
    if sigma > 0.3:
        alpha = cv2.GaussianBlur(alpha, (0, 0), sigma)
    alpha = alpha[..., None]
    return (alpha * rgb + (1 - alpha) * background).astype(np.uint8)
