"""videodex.perception"""
