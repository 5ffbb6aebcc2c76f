"""videodex.policy"""
