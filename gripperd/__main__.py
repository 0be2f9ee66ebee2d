"""``python -m gripperd``: the ``gripperd`` command (``gripperd.commands.main``)."""

import sys

from gripperd.commands.main import main

sys.exit(main())
