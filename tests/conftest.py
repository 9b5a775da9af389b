"""Settings every test process needs before anything imports Ray."""

from __future__ import annotations

import os

# Ray reads this when it is first imported: 0 keeps every socket of an embedded Ray on 127.0.0.1,
# whichever test module happens to import ray first (distpatrol.launch.ray_backend sets it too).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
