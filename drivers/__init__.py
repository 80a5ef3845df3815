"""wheelassist drivers: CAN bus access, the DBC codec with E2E protection, the simulated WHILL."""
