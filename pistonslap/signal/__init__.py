"""pistonslap.signal"""
