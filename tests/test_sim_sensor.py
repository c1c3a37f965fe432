"""Sensor realism: exposure, blur, noise and JPEG change an image the way a cheap camera does."""
import cv2
import numpy as np

from sim.sensor import SensorModel


def scene_like():
    """A 320x240 picture with flat areas and sharp edges (a wall, a door, a floor)."""
    img = np.full((240, 320, 3), 200, np.uint8)
    img[150:] = (90, 70, 50)
    img[30:200, 120:190] = (120, 60, 40)
    return img


def decode(jpeg: bytes) -> np.ndarray:
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def test_output_is_a_jpeg_of_the_same_size_close_to_the_input():
    img = scene_like()
    out = decode(SensorModel().apply(img, np.random.default_rng(1)))
    assert out.shape == img.shape
    diff = np.abs(out.astype(int) - img.astype(int))
    assert 0.5 < diff.mean() < 40          # changed, but still the same picture
    assert out[5:25, 5:100].std() > 0.5    # noise on a flat wall


def test_same_generator_state_same_bytes_and_different_states_differ():
    img = scene_like()
    a = SensorModel().apply(img, np.random.default_rng(7))
    b = SensorModel().apply(img, np.random.default_rng(7))
    c = SensorModel().apply(img, np.random.default_rng(8))
    assert a == b and a != c


def test_blur_softens_edges_and_exposure_scales_brightness():
    img = scene_like()
    sharp = SensorModel(blur=(0.0, 0.0), noise=(0.0, 0.0), exposure=(1.0, 1.0), jpeg_quality=(95, 95))
    soft = SensorModel(blur=(1.5, 1.5), noise=(0.0, 0.0), exposure=(1.0, 1.0), jpeg_quality=(95, 95))
    dark = SensorModel(blur=(0.0, 0.0), noise=(0.0, 0.0), exposure=(0.6, 0.6), jpeg_quality=(95, 95))
    rng = np.random.default_rng
    edge = lambda im: np.abs(np.diff(im[100, 100:210].astype(int), axis=0)).max()  # noqa: E731
    assert edge(decode(soft.apply(img, rng(0)))) < edge(decode(sharp.apply(img, rng(0))))
    assert decode(dark.apply(img, rng(0))).mean() < 0.75 * decode(sharp.apply(img, rng(0))).mean()
