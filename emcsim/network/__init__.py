"""The edge network: HARQ latency profiles, server coverage and server placement."""
