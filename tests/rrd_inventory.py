"""Inventory of a Rerun recording, read with the Rerun SDK (an independent reader for tests/view.rs).

    python rrd_inventory.py RECORDING.rrd

Prints JSON: the SDK version, the number of recordings in the file, and per entity path the rows logged on
timelines, the static rows, the timelines, and the component columns with the number of instances in their
first row (e.g. the strips of a line-strip entity), and for nested components the points of the first element
(e.g. the points of the first strip).
"""

import json
import sys

import rerun as rr
from rerun.experimental import RrdReader


def main(path):
    reader = RrdReader(path)
    entities = {}
    for chunk in reader.stream():
        entry = entities.setdefault(
            chunk.entity_path,
            {"rows": 0, "static_rows": 0, "timelines": [], "components": {}},
        )
        if chunk.is_static:
            entry["static_rows"] += chunk.num_rows
        else:
            entry["rows"] += chunk.num_rows
        for timeline in chunk.timeline_names:
            if timeline not in entry["timelines"]:
                entry["timelines"].append(timeline)
        batch = chunk.to_record_batch()
        for name, column in zip(batch.schema.names, batch.columns):
            if chunk.timeline_names and name in chunk.timeline_names:
                continue
            if name in entry["components"] or len(column) == 0:
                continue
            first = column[0].as_py()
            entry["components"][name] = len(first) if isinstance(first, list) else 1
            # Nested lists (line strips): the points of the first element.
            if isinstance(first, list) and first and isinstance(first[0], list):
                entry.setdefault("first_element_points", {})[name] = len(first[0])
    print(
        json.dumps(
            {
                "version": rr.__version__,
                "recordings": len(reader.recordings()),
                "entities": entities,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
