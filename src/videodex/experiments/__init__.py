"""videodex.experiments"""
