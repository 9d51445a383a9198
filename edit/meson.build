# edit/: e3g-edit — part masks on the UV layout, attribute transfer and local editing of avatars.
