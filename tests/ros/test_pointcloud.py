"""A real sensor_msgs/PointCloud2 read without sensor_msgs_py (safefilter.ros.pointcloud): other
fields and padding skipped, rows with padding, both byte orders, float64, and bad clouds named."""

import numpy as np
import pytest
from sensor_msgs.msg import PointCloud2, PointField

from safefilter.ros.pointcloud import cloud_xyz


def _cloud(points, *, big_endian=False, kind="f4", row_padding=0, height=1):
    """x, y, z of ``kind`` after an intensity field, each point padded to 32 bytes."""
    points = np.asarray(points, dtype=float)
    width = len(points) // height
    order = ">" if big_endian else "<"
    datatype = {"f4": PointField.FLOAT32, "f8": PointField.FLOAT64}[kind]
    size = np.dtype(kind).itemsize
    dtype = np.dtype({"names": ["intensity", "x", "y", "z"], "formats": [order + "f4"] + [order + kind] * 3,
                      "offsets": [0, 4, 4 + size, 4 + 2 * size], "itemsize": 32})
    rows = []
    for row in range(height):
        block = np.zeros(width, dtype=dtype)
        block["intensity"] = 7.0
        block["x"], block["y"], block["z"] = points[row * width:(row + 1) * width].T
        rows.append(block.tobytes() + b"\xff" * row_padding)
    msg = PointCloud2()
    msg.height, msg.width, msg.point_step, msg.row_step = height, width, 32, 32 * width + row_padding
    msg.is_bigendian = big_endian
    msg.fields = [PointField(name="intensity", offset=0, datatype=PointField.FLOAT32, count=1)] + [
        PointField(name=name, offset=4 + i * size, datatype=datatype, count=1) for i, name in enumerate("xyz")]
    msg.data = b"".join(rows)
    return msg


POINTS = np.array([[1.0, -2.0, 0.25], [0.5, 0.125, -1.0], [np.nan, 3.0, 0.0], [-4.0, 0.0, 2.0]])


@pytest.mark.parametrize("big_endian", [False, True])
@pytest.mark.parametrize("kind", ["f4", "f8"])
def test_x_y_z_are_read_at_their_offsets(big_endian, kind):
    got = cloud_xyz(_cloud(POINTS, big_endian=big_endian, kind=kind))
    np.testing.assert_array_equal(got, POINTS)  # exact in float32: the values are binary fractions


def test_rows_with_padding():
    got = cloud_xyz(_cloud(POINTS, row_padding=12, height=2))
    np.testing.assert_array_equal(got, POINTS)


def test_bad_clouds_name_what_is_wrong():
    msg = _cloud(POINTS)
    msg.fields = [field for field in msg.fields if field.name != "z"]
    with pytest.raises(ValueError, match="'z'"):
        cloud_xyz(msg)
    short = _cloud(POINTS)
    short.data = bytes(short.data)[:-40]
    with pytest.raises(ValueError, match="data has"):
        cloud_xyz(short)
    odd = _cloud(POINTS)
    odd.fields[3].offset = 30
    with pytest.raises(ValueError, match="offset"):
        cloud_xyz(odd)
    assert cloud_xyz(_cloud(np.zeros((0, 3)))).shape == (0, 3)
