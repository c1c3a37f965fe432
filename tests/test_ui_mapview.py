"""Map view maths: a frustum at a capture's pose looks where the robot looked (app/ui/mapview.py)."""
import math

import numpy as np
import pytest
import viser

from app.ui.mapview import frustum_wxyz


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 2.0, -2.5])
def test_frustum_looks_along_the_yaw_over_the_map_plane(yaw):
    rotation = viser.transforms.SO3(frustum_wxyz(yaw)).as_matrix()
    look = rotation[:, 2]  # a camera looks along its local +Z
    # map x right, map y up = image y down: the map direction (cos, sin) is (cos, -sin) here
    assert np.allclose(look, [math.cos(yaw), -math.sin(yaw), 0.0], atol=1e-9)
    assert np.allclose(-rotation[:, 1], [0.0, 0.0, -1.0], atol=1e-9)  # its up points at the viewer
    assert np.isclose(np.linalg.det(rotation), 1.0)
