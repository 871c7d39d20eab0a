"""fsm_analysis."""
