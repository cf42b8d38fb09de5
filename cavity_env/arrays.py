"""The array type aliases every layer shares (annotations only; shapes and units are stated where used)."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]
"""A float32 or float64 array."""
IntArray = NDArray[np.int64]
"""An int64 index array."""
BoolArray = NDArray[np.bool_]
"""A boolean mask."""
