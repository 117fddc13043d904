"""Operations tools of a plant install (backups of the job database)."""
