"""fsm_control."""
