import sys

from uamcas_mav.cli import main

sys.exit(main())
