"""pistonslap.fe_block"""
