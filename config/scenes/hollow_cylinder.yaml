# Advection-diffusion in a hollow cylinder (seed paper, Sec. 3.2, Figs. 3-6): a ring of square
# cross section, radii 0.25 to 0.5, height 0.25, axis z through the origin, rotating rigidly at
# omega = 4 rad/s about z. The initial density is uniform in a ball spanning the cross section
# (radius 0.125 centred at radius 0.375). The paper uses kappa = 0 (pure advection, Fig. 3),
# 0.001 (Fig. 4) and 0.01 (under-resolved, Fig. 6): override with `--ros-args -p kappa:=K`.
# The paper's 723 nodes / 2,215 MPs need a surface denser than the interior (a uniform spacing
# cannot have both: 0.0275 m gives 577 / 2,591, 0.0255 m 723 / 3,250): 625 Fibonacci points on
# the sphere and a BCC lattice of spacing 0.03875 m (0.31 R) kept 0.6 spacings inside give
# 724 nodes / 2,218 MPs (scanned with seed 1; within 0.2 % of the paper's counts).
name: hollow_cylinder
dimension: 3
container: {type: square_ring, inner_radius: 0.25, outer_radius: 0.5, z_min: -0.125, z_max: 0.125}
initial:
  center: [0.375, 0.0, 0.0]
  radius: 0.125
  density: 1.0
  mesh: {surface_points: 625, interior_spacing: 0.03875, margin: 0.6}
  seed: 1
kappa: 0.001
advection: {type: rigid, angular_velocity: [0.0, 0.0, 4.0], center: [0.0, 0.0, 0.0]}
accuracy: balanced
end_time: 20.0
