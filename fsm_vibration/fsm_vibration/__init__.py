"""fsm_vibration."""
