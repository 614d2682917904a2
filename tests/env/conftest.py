import os
import sys

os.environ.setdefault("TI_OFFLINE_CACHE_FILE_PATH", os.path.join(os.path.dirname(__file__), "..", "..", ".cache", "taichi"))
sys.path.insert(0, os.path.dirname(__file__))
