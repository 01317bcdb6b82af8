"""pistonslap.cases"""
