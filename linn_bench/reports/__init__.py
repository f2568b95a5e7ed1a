"""The leaderboard and the plots made from results."""
