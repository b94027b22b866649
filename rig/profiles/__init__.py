"""Built-in rig profiles (the same files as examples/profiles), for ``rig sim rig``."""
