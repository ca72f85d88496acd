"""`python -m fault_monitor.bag BAG...`: what `ros2 bag info` would say, plus any damage."""

import sys

from fault_monitor.bag.info import main

sys.exit(main())
