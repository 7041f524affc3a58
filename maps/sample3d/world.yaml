seed: 0
duration_s: 15.0
datum:
  latitude_deg: 48.2629
  longitude_deg: 11.6681
  altitude_m: 480.0
  frame: map = ENU
extent_m:
  x:
  - -20.0
  - 20.0
  y:
  - -16.0
  - 16.0
ground:
  ramp_start_x_m: 0.0
  ramp_length_m: 8.0
  yard_height_m: 1.0
  profile: z = yard_height * smootherstep((x - ramp_start_x) / ramp_length), flat
    in y
objects:
- kind: building
  centre_m:
  - -9.342
  - -13.025
  size_m:
  - 6.167
  - 3.251
  - 5.115
  yaw_deg: -5.115
- kind: building
  centre_m:
  - -1.112
  - -13.415
  size_m:
  - 6.457
  - 3.537
  - 6.396
  yaw_deg: -1.208
- kind: building
  centre_m:
  - 10.128
  - -13.365
  size_m:
  - 6.733
  - 4.843
  - 3.583
  yaw_deg: -1.763
- kind: building
  centre_m:
  - -9.948
  - 13.003
  size_m:
  - 4.021
  - 3.887
  - 5.332
  yaw_deg: 3.678
- kind: building
  centre_m:
  - -1.799
  - 12.967
  size_m:
  - 5.425
  - 3.941
  - 4.11
  yaw_deg: 6.278
- kind: building
  centre_m:
  - 12.233
  - 13.145
  size_m:
  - 5.087
  - 4.304
  - 6.223
  yaw_deg: 1.958
- kind: building
  centre_m:
  - -17.707
  - -0.647
  size_m:
  - 2.912
  - 6.684
  - 5.267
  yaw_deg: -3.031
- kind: building
  centre_m:
  - 17.835
  - -2.793
  size_m:
  - 3.1
  - 7.239
  - 3.843
  yaw_deg: 2.44
- kind: building
  centre_m:
  - -4.238
  - 0.52
  size_m:
  - 6.884
  - 3.627
  - 7.081
  yaw_deg: 3.958
- kind: building
  centre_m:
  - 3.621
  - -0.967
  size_m:
  - 5.497
  - 4.906
  - 6.123
  yaw_deg: 5.084
- kind: pillar
  centre_m:
  - -18.04
  - 7.893
  radius_m: 0.176
  height_m: 2.95
- kind: tree
  centre_m:
  - 18.365
  - 11.057
  trunk_radius_m: 0.129
  trunk_height_m: 2.572
  crown: sphere
  crown_radius_m: 1.166
- kind: pillar
  centre_m:
  - -13.874
  - 10.108
  radius_m: 0.218
  height_m: 3.317
- kind: pillar
  centre_m:
  - -15.74
  - 8.41
  radius_m: 0.261
  height_m: 3.354
- kind: tree
  centre_m:
  - -10.342
  - -2.894
  trunk_radius_m: 0.15
  trunk_height_m: 2.428
  crown: sphere
  crown_radius_m: 1.16
- kind: pillar
  centre_m:
  - 10.276
  - 3.916
  radius_m: 0.161
  height_m: 2.908
- kind: pillar
  centre_m:
  - 15.667
  - -12.55
  radius_m: 0.174
  height_m: 3.099
- kind: tree
  centre_m:
  - 2.002
  - 9.618
  trunk_radius_m: 0.133
  trunk_height_m: 2.243
  crown: cone
  crown_radius_m: 1.019
- kind: pillar
  centre_m:
  - 17.779
  - 13.654
  radius_m: 0.159
  height_m: 2.898
- kind: pillar
  centre_m:
  - -9.885
  - -0.795
  radius_m: 0.187
  height_m: 3.545
- kind: tree
  centre_m:
  - -18.111
  - 5.205
  trunk_radius_m: 0.142
  trunk_height_m: 2.078
  crown: sphere
  crown_radius_m: 1.45
- kind: pillar
  centre_m:
  - -16.225
  - -13.354
  radius_m: 0.187
  height_m: 2.883
- kind: tree
  centre_m:
  - 17.149
  - -14.824
  trunk_radius_m: 0.162
  trunk_height_m: 2.2
  crown: cone
  crown_radius_m: 1.426
- kind: tree
  centre_m:
  - -16.934
  - 14.889
  trunk_radius_m: 0.196
  trunk_height_m: 2.383
  crown: cone
  crown_radius_m: 0.937
- kind: tree
  centre_m:
  - 17.476
  - 2.554
  trunk_radius_m: 0.198
  trunk_height_m: 2.434
  crown: cone
  crown_radius_m: 1.077
- kind: tree
  centre_m:
  - 9.896
  - -2.03
  trunk_radius_m: 0.121
  trunk_height_m: 2.096
  crown: sphere
  crown_radius_m: 1.385
- kind: pillar
  centre_m:
  - -7.2
  - -3.523
  radius_m: 0.192
  height_m: 3.711
- kind: pillar
  centre_m:
  - -1.795
  - -3.887
  radius_m: 0.224
  height_m: 3.615
triangles: 23544
drive:
  loop_length_m: 74.849555922
  speed_m_s: 1.0
  stand_still_s: 1.0
  distance_m: 13.5
map:
  points: 58499
  voxel_m: 0.25
  noise_std_m: 0.015
lidar:
  rings: 16
  fov_deg:
  - -15.0
  - 15.0
  columns: 225
  rate_hz: 10.0
  max_range_m: 60.0
  range_noise_std_m: 0.01
mounts:
  lidar:
    xyz_m:
    - 0.1
    - 0.0
    - 1.0
    rpy_rad:
    - 0.0
    - 0.01
    - 0.03
  imu:
    xyz_m:
    - 0.05
    - -0.02
    - 0.25
    rpy_rad:
    - 0.0
    - 0.0
    - 1.570796327
  gnss:
    xyz_m:
    - -0.2
    - 0.0
    - 1.3
    rpy_rad:
    - 0.0
    - 0.0
    - 0.0
imu:
  rate_hz: 200.0
  gyro_noise_std_rad_s: 0.002
  accel_noise_std_m_s2: 0.02
  gyro_bias_rad_s:
  - -0.003111425
  - 0.000247592
  - 0.002112523
  accel_bias_m_s2:
  - 0.056365151
  - 0.126055229
  - 0.033626624
gnss:
  rate_hz: 5.0
  horizontal_noise_std_m: 0.02
  vertical_noise_std_m: 0.03
  outage_s: null
  jump: null
odometry:
  translation_scale: -0.013461612
  heading_drift_deg_per_m: -0.218628116
