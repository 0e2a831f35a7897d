"""DeReCo's three stages, the paper's baseline methods, delayed privilege and expert starts."""
