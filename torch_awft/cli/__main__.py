import sys

from torch_awft.cli.main import main

sys.exit(main())
