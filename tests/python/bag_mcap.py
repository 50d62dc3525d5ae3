"""Reads the MCAP files of a bag with the mcap + mcap-ros2-support packages and prints JSON.

usage: bag_mcap.py [--out FILE] [--stream] FILE.mcap...

Default: indexed reading (summary, statistics, metadata records) and every message decoded.
--stream: a streaming read from the start that needs no summary or footer (as after a crash);
it decodes every message up to the first damaged or missing record and reports the error there.
"""

import json
import sys

from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from bag_common import args, emit, summarize


def indexed(path):
    out = {'path': path, 'messages': []}
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        out['profile'] = header.profile
        summary = reader.get_summary()
        out['schemas'] = {
            s.name: {'encoding': s.encoding, 'data': s.data.decode()} for s in summary.schemas.values()
        }
        out['channels'] = {
            c.topic: {
                'encoding': c.message_encoding,
                'schema': summary.schemas[c.schema_id].name,
                'metadata': dict(c.metadata),
            }
            for c in summary.channels.values()
        }
        stats = summary.statistics
        out['summary_counts'] = {
            summary.channels[cid].topic: n for cid, n in stats.channel_message_counts.items()
        }
        out['summary_message_count'] = stats.message_count
        out['chunk_count'] = stats.chunk_count
        out['chunk_compression'] = sorted({ci.compression for ci in summary.chunk_indexes})
        out['metadata'] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out['messages'].append(
                {
                    'topic': channel.topic,
                    'log_time': message.log_time,
                    'publish_time': message.publish_time,
                    'header': list(message.data[:4]),
                    'value': summarize(schema.name, decoded),
                }
            )
    return out


def stream(path):
    out = {'path': path, 'messages': [], 'error': None}
    factory = DecoderFactory()
    schemas, channels, decoders = {}, {}, {}
    with open(path, 'rb') as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    schema = schemas[channel.schema_id]
                    if channel.id not in decoders:
                        decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                    decoded = decoders[channel.id](record.data)
                    out['messages'].append(
                        {
                            'topic': channel.topic,
                            'log_time': record.log_time,
                            'value': summarize(schema.name, decoded),
                        }
                    )
        except Exception as e:  # noqa: BLE001 - a truncated file ends in some error; report it
            out['error'] = f'{type(e).__name__}: {e}'
    return out


def main():
    argv = args()
    mode = stream if argv and argv[0] == '--stream' else indexed
    paths = argv[1:] if mode is stream else argv
    emit([mode(p) for p in paths])


if __name__ == '__main__':
    main()
