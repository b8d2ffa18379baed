"""Layer 3: the model as CasADi graphs (`graphs`), built from `nlp_isac.model.secrecy`'s slot
algebra over the CasADi `ops` namespace (`ops`)."""
