"""Software-in-the-loop: the generated controller as a CAN node against the Python plant."""
