"""``python -m gripperd``: the ``gripperd`` command (``gripperd.cli.main``)."""

import sys

from gripperd.cli.main import main

sys.exit(main())
