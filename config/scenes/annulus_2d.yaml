# 2-D analogue of the hollow cylinder (solved in 2-D): a disc of radius 0.125 spanning an
# annulus of radii 0.25 to 0.5 (centred at radius 0.375), rotating at omega = 4 rad/s about the
# centre, kappa = 0.001. The inner wall is concave (feature size R = 0.25).
name: annulus_2d
dimension: 2
container: {type: annulus, center: [0.0, 0.0], inner_radius: 0.25, outer_radius: 0.5}
initial:
  center: [0.375, 0.0]
  radius: 0.125
  density: 1.0
  mesh: {spacing: 0.02}
  seed: 1
kappa: 0.001
advection: {type: rigid, angular_velocity: [0.0, 0.0, 4.0], center: [0.0, 0.0]}
accuracy: balanced
end_time: 20.0
