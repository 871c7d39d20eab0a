"""Control laws, one file each; every module here registers its law on import."""
