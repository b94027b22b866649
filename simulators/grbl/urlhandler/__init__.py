"""pyserial URL handlers of the simulators (``protocol_<scheme>`` modules)."""
