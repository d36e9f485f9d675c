"""pydrake ``LeafSystem`` s: each a thin shell around functions in ``core``."""
