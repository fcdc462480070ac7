"""Reading an MCAP export back with the real `mcap` reader (for the export tests)."""

from __future__ import annotations

import io
import json
from typing import Any

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def read_mcap(data: bytes) -> tuple[Any, list[tuple[str, int, Any]], dict[str, str]]:
    """Summary, (topic, log_time, decoded) of every message, and the retrace metadata."""
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    messages = []
    for schema, channel, message in reader.iter_messages():
        if channel.message_encoding == "json":
            decoded = json.loads(message.data)
        else:
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            decoded = decoders[channel.id](message.data)
        messages.append((channel.topic, message.log_time, decoded))
    meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, messages, meta.get("retrace", {})
