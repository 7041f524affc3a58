image: m.pgm
resolution: 2001-02-30
