"""`python -m emotive_core.train` (and `torchrun ... -m emotive_core.train`): `emotive-train`."""

import sys

from emotive_core.train.cli import main

sys.exit(main())
