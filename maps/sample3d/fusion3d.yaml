# fusion3d on the 3D sample: the datum simulate3d used for its GNSS (world.yaml), so fixes land in the map frame.
backend: fusion3d
params:
  datum_latitude: 48.2629
  datum_longitude: 11.6681
  datum_altitude: 480.0
