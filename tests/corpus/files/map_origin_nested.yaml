image: m.pgm
resolution: 0.05
origin: [[[[[[[[1, 2, 3, 4, 5, 6, 7, 8, 9]]]]]]], 0, 0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
