"""evt3 for event messages: the word decoder / encoder of `emotive_core.recordings.evt3_words`.

The decoder lives in emotive_core so that Prophesee RAW files and ROS `EventPacket`s share
one implementation. This name is that same module object (not a copy of its names), so
`msg_adapters.evt3.X` and `emotive_core.recordings.evt3_words.X` are one object, module
state (the compiled numba kernels) included. What a packet's header adds to the words
(telling a 24-bit wrap from a jump back) is `msg_adapters.events.PacketDecoder`'s job.
"""

from __future__ import annotations

import sys

from emotive_core.recordings import evt3_words

sys.modules[__name__] = evt3_words
