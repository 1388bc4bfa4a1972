"""How a log's messages became records: why ``build`` counts other figures than ``info``.

``aigtool info`` counts the messages (frames) a log holds; the pipeline counts the records
decoded from them. The two differ where one message gives several records (a TFMessage gives
one Transform per entry, a serial foot frame one FootForce per leg, a range frame its Range and
the head's JointState) and where a message gives none (a topic aigtool does not map, a message
skipped or lost to damage). :func:`record_account` says which (docs/pipeline.md, "Records").
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from aigtool.ingest.log import LogReader
from aigtool.ingest.records import Record
from aigtool.ingest.table import RecordTable


def _count(n: int, unit: str) -> str:
    return f"{n:,} {unit}{'' if n == 1 else 's'}"


def record_account(reader: LogReader, records: Sequence[Record]) -> dict[str, Any]:
    """Return the message count and why the record count differs from it, for summary.json.

    Parameters
    ----------
    reader : LogReader
        The log, after its records were read (its :attr:`~LogReader.usage` is then complete).
    records : sequence of Record
        Every record read from it.

    Returns
    -------
    dict
        ``messages`` (what the log holds, as ``aigtool info`` counts it) and ``records_note``:
        one clause per topic (frame type) whose messages gave more records than messages, and
        one for the messages that gave none; empty when the counts agree.
    """
    unit = "frame" if reader.format == "serial" else "message"
    made = Counter(records.sources() if isinstance(records, RecordTable)
                   else (r.source for r in records))
    parts = [f"{topic}: {_count(made[topic], 'record')} from {_count(u.records, unit)}"
             for topic, u in sorted(reader.usage.items()) if made[topic] > u.records]
    none = reader.message_count - sum(u.records for u in reader.usage.values())
    if none > 0:
        parts.append(f"{_count(none, unit)} gave no record (topics not mapped, messages skipped "
                     "or lost: `aigtool info` lists them)")
    return {"messages": reader.message_count, "records_note": "; ".join(parts)}
