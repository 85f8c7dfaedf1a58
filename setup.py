"""Shim for colcon's ament_python build (``colcon build`` calls setup.py).

Everything is declared in pyproject.toml; setup.cfg puts the console scripts
into ``lib/safefilter`` for ``ros2 run`` under colcon only.
"""

from setuptools import setup

setup()
