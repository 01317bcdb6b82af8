"""pistonslap.engine_model"""
