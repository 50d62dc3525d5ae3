# The expanding sphere of the seed paper (Sec. 3.1, Figs. 1-2), coarse mesh of Table I:
# a ball of radius 1 and uniform density 1 diffusing inside a spherical container of radius 7.
# The paper gives no kappa: results depend on kappa t only, so kappa = 1.
# mesh: coarse gives 214 nodes / 666 MPs with seed 1 (Table I: 235 / 593), sized for accuracy
# (docs/numerics.md#meshes).
name: expanding_sphere_coarse
dimension: 3
container: {type: sphere, center: [0.0, 0.0, 0.0], radius: 7.0}
initial:
  center: [0.0, 0.0, 0.0]
  radius: 1.0
  density: 1.0
  mesh: coarse
  seed: 1
kappa: 1.0
advection: {type: none}
accuracy: balanced
end_time: 0.5
