"""hhbus_hst_ctrl: HST displacement strategies (fixed, ideal, fuzzy, pi) behind one interface."""
