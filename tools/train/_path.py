"""Puts tools/reference on sys.path: the training pipeline reuses the reference's network."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "reference"))
