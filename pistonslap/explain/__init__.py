"""pistonslap.explain"""
