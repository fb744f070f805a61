"""swimbench.optim"""
