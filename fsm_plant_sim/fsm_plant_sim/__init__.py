"""fsm_plant_sim."""
