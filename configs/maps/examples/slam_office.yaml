# Written by make_slam_office.py, as Nav2's map_saver_cli writes one (free_thresh 0.25).
image: slam_office.pgm
mode: trinary
resolution: 0.05
origin: [-4.3, -2.1, 0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
