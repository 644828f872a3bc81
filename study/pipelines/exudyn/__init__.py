"""The typical model with connecting rods in Exudyn (standing in for MSC Adams); see README.md here."""
