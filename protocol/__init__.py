"""The contract between processes: messages and their codec, key expressions, sessions."""
