"""``python -m gaavoid_cosim.cli``: the same as the ``gaavoid`` command."""

import sys

from gaavoid_cosim.cli.main import main

sys.exit(main())
