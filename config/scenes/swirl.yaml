# LeVeque's time-reversing single vortex (LeVeque 1996; no closed-form flow map, integrated by
# Dormand-Prince 5(4)) in the unit square: a disc of radius 0.15 centred at (0.5, 0.75) is wound
# into a thin spiral until t = T/2 = 2 s, then unwound: at T = 4 s every MP is back at its start
# (to the integrator's tolerance). kappa = 0: pure advection; the container is the field's
# invariant square. Give `--ros-args -p kappa:=K` for advection-diffusion in the swirl.
name: swirl
dimension: 2
container: {type: box, min: [0.0, 0.0], max: [1.0, 1.0]}
initial:
  center: [0.5, 0.75]
  radius: 0.15
  density: 1.0
  mesh: {spacing: 0.015}
  seed: 1
kappa: 0.0
advection: {type: swirl, period: 4.0, amplitude: 1.0, center: [0.5, 0.5], scale: 1.0}
accuracy: balanced
end_time: 4.0
