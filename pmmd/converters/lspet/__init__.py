"""HR-LSPET (``pmmd-prepare lspet``): the LSP converter with HR-LSPET's layout."""
