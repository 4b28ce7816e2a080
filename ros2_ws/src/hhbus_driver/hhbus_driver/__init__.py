"""hhbus_driver: Driving-cycle library (built-in Bogota-like urban cycle, square test signal, UITP SORT 1-3, user CSV), fuzzy driver core and pedal maps."""
