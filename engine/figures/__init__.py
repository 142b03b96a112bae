"""Every plot and picture: the figures of a sweep drawn onto matplotlib objects the caller owns,
the whole figures at their standard sizes, the p(m)-by-region figure, and the pictures of a
plate's fragments."""
