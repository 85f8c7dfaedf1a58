# A world for the obstacle emulator (safefilter obstacle-study --world config/worlds/obstacle_world.yaml):
# a 6 m x 4 m room, a doorway, two boxes, a corridor and a moving disc. Units: m, rad, m/s.
walls:
  - [0, 0, 6, 0]
  - [6, 0, 6, 4]
  - [6, 4, 0, 4]
  - [0, 4, 0, 0]
  - [2.0, 0.0, 2.0, 1.5]     # a doorway 1.0 m wide at x = 2
  - [2.0, 2.5, 2.0, 4.0]
  - [3.5, 1.5, 5.0, 1.5]     # a corridor 1.0 m wide
  - [3.5, 2.5, 5.0, 2.5]
boxes:
  - {center: [1.0, 3.0], size: [0.4, 0.4], yaw: 0.3}
  - {center: [2.8, 0.8], size: [0.5, 0.3], yaw: 0.0}
discs:
  - {center: [3.0, 1.2], radius: 0.15, to: [3.0, 2.8], speed: 0.2}
start: [0.5, 2.0, 0.0]
goal: [5.5, 2.0]
