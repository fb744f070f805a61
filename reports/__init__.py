"""swimbench.reports"""
