import sys

from gyrofit.cli import main

sys.exit(main())
