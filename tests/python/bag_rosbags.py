"""Reads a bag directory with rosbags' AnyReader (which registers the types from the definitions
embedded in the bag and rejects a type whose RIHS01 hash does not match its definition) and
prints JSON: the metadata as rosbags parsed it, per-topic counts and every decoded message.

usage: bag_rosbags.py [--out FILE] BAG_DIR
"""

import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from ruamel.yaml import YAML

from bag_common import args, emit, summarize


def main():
    bag = Path(args()[0])
    out = {'topics': {}, 'messages': []}
    # metadata.yaml parsed by an independent YAML parser (rosbags' own reader parses it too).
    out['metadata_yaml'] = YAML(typ='safe').load((bag / 'metadata.yaml').read_text())
    # No default typestore: every type must come from the bag's own definitions.
    with AnyReader([bag]) as reader:
        out['message_count'] = reader.message_count
        out['start_time'] = reader.start_time
        out['end_time'] = reader.end_time
        for c in reader.connections:
            out['topics'][c.topic] = {
                'type': c.msgtype,
                'count': c.msgcount,
                'hash': c.digest,
                'qos': [
                    {
                        'history': q.history.name.lower(),
                        'depth': q.depth,
                        'reliability': q.reliability.name.lower(),
                        'durability': q.durability.name.lower(),
                    }
                    for q in c.ext.offered_qos_profiles
                ],
            }
        out['hash_checked'] = {
            t: reader.typestore.hash_rihs01(v['type']) for t, v in out['topics'].items()
        }
        for c, t, raw in reader.messages():
            msg = reader.deserialize(raw, c.msgtype)
            out['messages'].append(
                {'topic': c.topic, 'log_time': t, 'value': summarize(c.msgtype, msg)}
            )
    emit(out)


if __name__ == '__main__':
    main()
