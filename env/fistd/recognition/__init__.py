"""Recognition from touch (paper Section III-A, IV-B, Table I).

- :mod:`fistd.recognition.dataset`: Alg. 1 training samples and Triangle-Net descriptors, both
  made by the Rust core so that training and inference see the same numbers;
- :mod:`fistd.recognition.models`: Triangle-Net, PointNet and DGCNN in PyTorch (import needs torch);
- :mod:`fistd.recognition.train`: ``fistd train-classifier`` (``main(argv)``);
- :mod:`fistd.recognition.testset`: the tactile test set made with the env's probe;
- :mod:`fistd.recognition.table1`: ``fistd table1`` (``main(argv)``);
- :class:`Recognizer`: classify with Triangle-Net (Rust inference, no torch) and register the
  top-5 candidates with scale.
"""

from fistd.recognition.recognizer import DEFAULT_WEIGHTS, SUPPORT_SET, Hypotheses, Recognition, Recognizer

__all__ = ["DEFAULT_WEIGHTS", "SUPPORT_SET", "Hypotheses", "Recognition", "Recognizer"]
