import os
import sys

_bench = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, _bench)
sys.path.insert(0, os.path.join(os.path.dirname(_bench), "tools", "reference"))
