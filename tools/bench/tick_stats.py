"""The node's tick-rate figures (docs/performance.md, "The node at 30 Hz") from an otm_sim recording's ~/status (one message a tick): tick
rate and achieved real-time factor after the first second, late ticks after it, and the
distribution of a tick's solver work (step_wall_time) against the tick period.

    target/pyenv/bin/python tools/bench/tick_stats.py BAG_DIR [RATE_HZ]
"""
import glob, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

bag = sys.argv[1]
rate = float(sys.argv[2]) if len(sys.argv) > 2 else 30.0
period = 1.0 / rate
rows = []
for f in sorted(glob.glob(f"{bag}/**/*.mcap", recursive=True)):
    with open(f, "rb") as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, m, msg in r.iter_decoded_messages(topics=["/otm_sim/status"]):
            rows.append((m.log_time * 1e-9, msg.sim_time, msg.step_wall_time, msg.late_ticks,
                         msg.substeps, msg.step))
if len(rows) < 3:
    sys.exit(f"{bag}: too few ~/status messages ({len(rows)})")
rows.sort()
t0 = rows[0][0]
w = [r for r in rows if r[0] >= t0 + 1.0]
span = w[-1][0] - w[0][0]
work = sorted(r[2] for r in w)
pct = lambda p: work[min(len(work) - 1, int(p * len(work)))]
print(f"{bag}: {len(rows)} ticks; after the first second: {len(w)} ticks over {span:.1f} s")
print(f"  tick rate {(len(w) - 1) / span:.2f} Hz (asked {rate:g}); real-time factor "
      f"{(w[-1][1] - w[0][1]) / span:.3f}; late ticks {w[-1][3] - w[0][3]}")
print(f"  tick work [ms]: median {1e3 * pct(0.5):.2f}, p95 {1e3 * pct(0.95):.2f}, "
      f"p99 {1e3 * pct(0.99):.2f}, max {1e3 * work[-1]:.2f}; p95 = {100 * pct(0.95) / period:.0f} % "
      f"of the {1e3 * period:.1f} ms period; substeps per tick (last) {w[-1][4]}, steps {w[-1][5]}")
