"""A ``sensor_msgs/PointCloud2``'s x, y, z as a numpy array, without ``sensor_msgs_py`` (not a wheel).

The fields named ``x``, ``y``, ``z`` are read at their offsets in each ``point_step``, in the
cloud's byte order, for any of PointCloud2's numeric types; padding and other fields are skipped.
A cloud without them, or with a size that does not add up, is a ``ValueError`` naming the field.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cloud_xyz"]

#: PointField datatypes (sensor_msgs/msg/PointField): INT8 ... FLOAT64.
_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def cloud_xyz(msg) -> np.ndarray:
    """The cloud's points as (width * height, 3) float64 (NaN points kept: the caller drops them)."""
    fields = {field.name: field for field in msg.fields}
    for name in ("x", "y", "z"):
        if name not in fields:
            raise ValueError(f"fields has no {name!r} (fields: {sorted(fields)})")
        if fields[name].datatype not in _TYPES:
            raise ValueError(f"fields[{name!r}].datatype {fields[name].datatype} is not a PointField type")
    count = int(msg.width) * int(msg.height)
    step = int(msg.point_step)
    data = bytes(msg.data)
    if count == 0:
        return np.zeros((0, 3))
    order = ">" if msg.is_bigendian else "<"
    for name in ("x", "y", "z"):
        size = np.dtype(_TYPES[fields[name].datatype]).itemsize
        if fields[name].offset + size > step:
            raise ValueError(f"fields[{name!r}].offset {fields[name].offset} does not fit point_step {step}")
    rows = int(msg.row_step)
    if rows < msg.width * step or len(data) < rows * (msg.height - 1) + msg.width * step:
        raise ValueError(f"data has {len(data)} bytes, fewer than width {msg.width} x height {msg.height} points "
                         f"of point_step {step} (row_step {rows})")
    dtype = np.dtype({"names": ["x", "y", "z"],
                      "formats": [order + _TYPES[fields[name].datatype] for name in ("x", "y", "z")],
                      "offsets": [fields[name].offset for name in ("x", "y", "z")], "itemsize": step})
    points = np.empty((count, 3))
    for row in range(int(msg.height)):
        view = np.frombuffer(data, dtype=dtype, count=int(msg.width), offset=row * rows)
        block = points[row * msg.width:(row + 1) * msg.width]
        block[:, 0], block[:, 1], block[:, 2] = view["x"], view["y"], view["z"]
    return points
