"""Reporting: `report` is the `pursuit-report` command, `render` the `pursuit-render` command,
`sweep` the `pursuit-sweep` command (a search's trials); the
report's tables (`tables`) and media (`media`), training curves (`curves`), episode plots (`plots`)
and videos (`video`). Reads what training and evaluation wrote. Import from the modules."""
