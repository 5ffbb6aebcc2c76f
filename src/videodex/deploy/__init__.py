"""videodex.deploy"""
