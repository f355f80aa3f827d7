class AssetError(Exception):
    """A bad asset input; str() is one line naming the file and the problem."""
