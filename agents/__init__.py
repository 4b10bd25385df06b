"""Controllers: the remote AUV controller (chapter 2) and, later, the vehicle controllers (chapter 3)."""
