# The default map of `bvip up` (made by deploy/maps/make_hall.py): a 20 m x 8 m hall.
image: hall.pgm
resolution: 0.05
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
