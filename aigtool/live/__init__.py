"""`aigtool live`: the build pipeline on a serial line, as the frames arrive.

One loop in one thread: it waits for bytes on the port (select), appends them to the capture
file, decodes them (protocol v1), puts the records in apply order
(:class:`aigtool.ingest.order.RecordOrder` with the serial stream's rule, as ``build`` does for a
capture) and feeds the :class:`aigtool.pipeline.Pipeline` with whatever has arrived, so the
batches grow by themselves when the machine falls behind (the bytes wait in the kernel's
buffer meanwhile). At every lift-off the footholds stage decides with the map as it stands;
the decision goes to stdout as one JSON line and, when cred(L) <= cred_min, a scan request
goes back to the robot (paper III-C).

Map snapshots are written by a forked child process, so that writing them does not hold up the
next decision; the final map is written the way ``build`` writes it, from the same pipeline
state that ``build`` reaches on the capture: ``aigtool build capture.serial`` gives the same
``map.aig``, byte for byte.

The rooms: :mod:`aigtool.live.port` (the serial line and the capture),
:mod:`aigtool.live.snapshots` (the snapshot writer), :mod:`aigtool.live.session`
(:class:`LiveSession`: open / step / finish, and :func:`run_live`), :mod:`aigtool.live.warm`
(the kernels compiled before the port opens).
"""

from __future__ import annotations

from aigtool.live.port import PortError, open_port, port_reason
from aigtool.live.session import LiveOptions, LiveResult, LiveSession, run_live, warm_up

__all__ = ["LiveOptions", "LiveResult", "LiveSession", "PortError", "open_port", "port_reason",
           "run_live", "warm_up"]

_port_reason = port_reason  # the name this function had before the package was split
