"""Layer 3: the model as CasADi graphs (`graphs`), above `nlp_isac.model.secrecy`."""
