# Bench scene of `cargo bench --bench ros` (the tick budget at 1e5 MPs and 30 Hz): the expanding
# sphere with a uniform mesh of about 1.0e5 material points (spacing 0.141 (10353 / 1e5)^(1/3),
# see docs/performance.md), a small kappa so that one solver substep covers a 1/30 s tick.
name: ros_bench_1e5
dimension: 3
container: {type: sphere, center: [0.0, 0.0, 0.0], radius: 7.0}
initial:
  center: [0.0, 0.0, 0.0]
  radius: 1.0
  density: 1.0
  mesh: {spacing: 0.0662}
  seed: 1
kappa: 0.001
advection: {type: none}
accuracy: balanced
end_time: 1000.0
