"""The MPC controllers: single layer (Eq. 11) and two layers (Sec. IV)."""
