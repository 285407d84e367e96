"""Stand-ins shared by the tests (pytest puts this folder on sys.path: `from fakes import ...`)."""

import numpy as np


class FixedClassifier:
    """A camera classifier that reads every frame as rainy with probability ``p_rainy``; as
    ``CameraClassifier.predict_proba``: (2,) for one frame (3, 84, 84), (B, 2) for a batch."""

    def __init__(self, p_rainy):
        self.p = p_rainy

    def predict_proba(self, frames):
        p = np.array([1 - self.p, self.p])
        return p if np.ndim(frames) == 3 else np.tile(p, (len(frames), 1))
