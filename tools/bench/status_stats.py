"""Per-node numbers from otm_sim MCAP recordings (tools/bench/contend_1e5.sh's, or any bag directory):
ticks, simulation time reached, the longest gap between ~/status messages (a stalled step), the
slowest tick and the failed shape-function solves. Streams the records, so an unfinished (killed)
recording is read up to its last whole chunk.

    target/pyenv/bin/python tools/bench/status_stats.py DIR [DIR ...]
"""
import glob, sys
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Schema
from mcap_ros2.decoder import DecoderFactory

for d in sys.argv[1:]:
    for f in sorted(glob.glob(f"{d}/**/*.mcap", recursive=True)):
        rows, schemas, channels, decoders = [], {}, {}, {}
        fac = DecoderFactory()
        try:
            for r in StreamReader(open(f, "rb")).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message) and channels[r.channel_id].topic == "/otm_sim/status":
                    ch = channels[r.channel_id]
                    if ch.id not in decoders:
                        sc = schemas[ch.schema_id]
                        decoders[ch.id] = fac.decoder_for(ch.message_encoding, sc)
                    msg = decoders[ch.id](r.data)
                    rows.append((r.log_time * 1e-9, msg.step_wall_time, msg.sim_time,
                                 getattr(msg, "failed_solves", -1), msg.neighbourhood_growths,
                                 msg.newton_fallbacks, msg.substeps, msg.step))
        except Exception as e:  # an unfinished file ends mid-record
            print(f"  ({f}: read stopped: {e!r})")
        if not rows:
            print(f, "no status"); continue
        gaps = [b[0] - a[0] for a, b in zip(rows, rows[1:])]
        g = max(gaps) if gaps else 0
        i = gaps.index(g) if gaps else 0
        print(f"{f}: {len(rows)} ticks over {rows[-1][0]-rows[0][0]:.0f} s wall, sim t {rows[-1][2]:.3f} s,"
              f" step {rows[-1][7]}; longest gap {g:.1f} s (after sim t {rows[i][2]:.3f});"
              f" slowest tick {max(r[1] for r in rows):.2f} s; failed solves max {max(r[3] for r in rows)}"
              f" sum {sum(max(r[3],0) for r in rows)}; growths {rows[-1][4]}, centroid fallbacks {rows[-1][5]}")
