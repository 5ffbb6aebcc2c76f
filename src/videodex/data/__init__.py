"""videodex.data"""
