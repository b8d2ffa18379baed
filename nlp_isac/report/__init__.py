"""Layer 9: the paper's figures (`plots`), each returning ``(fig, ax)``."""
