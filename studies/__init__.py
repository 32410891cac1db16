"""Experiments that produce bothrow's figures and tables; one module per study."""
