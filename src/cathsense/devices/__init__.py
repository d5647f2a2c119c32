"""Hardware devices (glove, master, robot) behind small interfaces with named backends."""
