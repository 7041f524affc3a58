backend: laser2d
1: 2
x: 3
