"""videodex.sim"""
