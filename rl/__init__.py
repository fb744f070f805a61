"""swimbench.rl"""
