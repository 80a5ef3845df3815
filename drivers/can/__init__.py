"""The CAN side: the DBC loader, end-to-end protection (CRC-8, alive counters), the codec with its
receiver and transmitter policies, and the guarded python-can bus."""
