"""`python -m sdlcs_jax._cli`: the `sdlcs` command."""

import sys

from . import main

sys.exit(main())
