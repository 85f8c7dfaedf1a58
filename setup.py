"""Shim for colcon's ament_python build (``colcon build`` calls setup.py).

Everything is declared in pyproject.toml, including the data files that
``ros2 run`` needs (the ament index entry, ``share/safefilter`` and the
``lib/safefilter/safety_filter`` executable).
"""

from setuptools import setup

setup()
