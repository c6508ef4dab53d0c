"""The rig seen from the outside: its Modbus register map, the emulated device, exclusive ownership."""
