"""Reading tracked runs back, for the tests: TensorBoard event folders through TensorBoard's own
`EventAccumulator`, and W&B offline runs from their .wandb file.

wandb >= 0.2x has no Python reader of its .wandb files any more (`wandb.sdk.internal.datastore`
went with the move to its Go core), and syncing needs the network, so `wandb_history` reads the
file as it is written: a 7-byte header (":W&B", magic 0xBEE1, version 0) and then LevelDB's log
format (32 KiB blocks of records: crc32c u32, length u16, type u8 [1 full, 2 first, 3 middle,
4 last], data), each whole record one `wandb_internal_pb2.Record`.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

BLOCK = 32768
HEADER = struct.Struct("<4sHB")


def scalars(logdir: Path) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value), ...]} of every scalar under `logdir`, as TensorBoard loads it
    (its purge of steps a restarted writer wrote again included)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(logdir), size_guidance={"scalars": 0, "images": 0})
    accumulator.Reload()
    return {tag: [(e.step, e.value) for e in accumulator.Scalars(tag)]
            for tag in accumulator.Tags()["scalars"]}


def images(logdir: Path) -> dict[str, list[bytes]]:
    """{tag: [encoded image bytes, ...]} of every image summary under `logdir`."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(logdir), size_guidance={"images": 0})
    accumulator.Reload()
    return {tag: [e.encoded_image_string for e in accumulator.Images(tag)]
            for tag in accumulator.Tags()["images"]}


def wandb_records(path: Path) -> list:
    """Every `Record` of a .wandb file, in order."""
    from wandb.proto import wandb_internal_pb2

    data = Path(path).read_bytes()
    ident, magic, version = HEADER.unpack_from(data)
    assert (ident, magic, version) == (b":W&B", 0xBEE1, 0), (ident, magic, version)
    records, pending, offset = [], b"", HEADER.size
    while offset + 7 <= len(data):
        left = BLOCK - offset % BLOCK
        if left < 7:  # the block's zero-filled tail
            offset += left
            continue
        _, length, kind = struct.unpack_from("<IHB", data, offset)
        if kind == 0 and length == 0:
            offset += left
            continue
        chunk = data[offset + 7: offset + 7 + length]
        offset += 7 + length
        pending = chunk if kind in (1, 2) else pending + chunk
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            records.append(record)
            pending = b""
    return records


def wandb_runs(folder: Path) -> list[dict]:
    """Every offline run in a wandb/ folder under `folder` (a sweep's: one per grid point): {"id", "group", "name", "config": {key: value},
    "history": [row, ...] with each row {key: value}}, oldest first."""
    runs = []
    for path in sorted(Path(folder).glob("**/wandb/offline-run-*/run-*.wandb")):
        run = {"history": [], "config": {}, "files": []}
        for record in wandb_records(path):
            kind = record.WhichOneof("record_type")
            if kind == "run":
                run.update(id=record.run.run_id, group=record.run.run_group, name=record.run.display_name)
                run["config"].update({i.key: json.loads(i.value_json) for i in record.run.config.update})
            elif kind == "config":
                run["config"].update({i.key: json.loads(i.value_json) for i in record.config.update})
            elif kind == "history":
                run["history"].append({i.key or "/".join(i.nested_key): json.loads(i.value_json)
                                       for i in record.history.item})
            elif kind == "files":
                run["files"] += [f.path for f in record.files.files]
        runs.append(run)
    return runs
