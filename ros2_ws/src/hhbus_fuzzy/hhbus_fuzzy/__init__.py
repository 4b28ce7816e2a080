"""hhbus_fuzzy: The one Mamdani fuzzy engine of hhbus (scikit-fuzzy membership primitives, vectorised evaluation) and MATLAB .fis read/write. No node."""
