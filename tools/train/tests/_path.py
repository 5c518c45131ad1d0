import os
import sys

_tools = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path[:0] = [os.path.join(_tools, "train"), os.path.join(_tools, "reference")]
