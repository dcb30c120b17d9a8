"""FLIP fluid stages (paper §3.1): P2G, forces and wind, pressure projection, G2P/APIC, advection."""
