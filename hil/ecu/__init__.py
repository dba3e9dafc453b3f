"""The reference controller: the ECU stand-in that runs the rigs' work cycles over CAN."""
