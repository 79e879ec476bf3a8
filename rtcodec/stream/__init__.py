"""Streams: the push encoder and decoder that join rt/, mesh/ and format/."""
