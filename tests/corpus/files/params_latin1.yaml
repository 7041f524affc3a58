# réglages
max_particles: 3000
