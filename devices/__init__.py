"""The emulated orthosis: wearer model, pneumatics and CAN nodes."""
