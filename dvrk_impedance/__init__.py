"""dVRK impedance control: description loader, control laws, controller node, bags."""
