# Advection and diffusion in a bucket (seed paper, Sec. 3.3, Figs. 7-8): a circular cylinder of
# radius 0.5 and length 0.25, axis z through the origin, rotating rigidly at omega = 4 rad/s
# about z. The initial density is uniform in a ball spanning the length (radius 0.125), off the
# axis (centred at radius 0.25: the paper does not say where). kappa = 0.0075 as in Fig. 7; the
# paper also runs 0.005 and 0.01 (override with `--ros-args -p kappa:=K`). Mesh as in hollow_cylinder.yaml.
name: bucket
dimension: 3
container: {type: cylinder, radius: 0.5, z_min: -0.125, z_max: 0.125}
initial:
  center: [0.25, 0.0, 0.0]
  radius: 0.125
  density: 1.0
  mesh: {surface_points: 625, interior_spacing: 0.03875, margin: 0.6}
  seed: 1
kappa: 0.0075
advection: {type: rigid, angular_velocity: [0.0, 0.0, 4.0], center: [0.0, 0.0, 0.0]}
accuracy: balanced
end_time: 40.0
