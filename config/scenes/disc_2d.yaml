# 2-D analogue of the bucket (solved in 2-D): a disc of radius 0.125 centred at (0.25, 0) in a
# circular container of radius 0.5, rotating at omega = 4 rad/s about the origin, kappa = 0.0075.
name: disc_2d
dimension: 2
container: {type: disc, center: [0.0, 0.0], radius: 0.5}
initial:
  center: [0.25, 0.0]
  radius: 0.125
  density: 1.0
  mesh: {spacing: 0.02}
  seed: 1
kappa: 0.0075
advection: {type: rigid, angular_velocity: [0.0, 0.0, 4.0], center: [0.0, 0.0]}
accuracy: balanced
end_time: 40.0
