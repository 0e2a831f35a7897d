"""``python -m hybrid_transport.cli``: the ``hybrid-transport`` command line."""

import sys

from hybrid_transport.cli.main import main

sys.exit(main())
