"""pistonslap.classifiers"""
