"""fsm_bringup."""
