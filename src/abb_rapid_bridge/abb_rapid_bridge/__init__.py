"""ABB IRB 120 over the RAPID socket protocol: codec, client, simulated controller, bridge node."""
