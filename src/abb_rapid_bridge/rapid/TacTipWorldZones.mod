MODULE TacTipWorldZones
    !***********************************************************
    ! Optional hardware-side backstop for TacTipServer.mod: a temporary world
    ! zone that stops the arm when the TCP leaves the workspace box (plus a
    ! margin), even during a MoveC arc or a jog the software checks never saw.
    ! Needs RobotWare option 608-1 World Zones; without it, do not load this
    ! module (TacTipServer then runs with its software limits only).
    !
    ! For a zone that is also active with no program running, define it as
    ! \Stat in a POWER ON event routine instead (see docs/abb_rapid_bridge.md).
    !
    ! NOT TESTED ON A CONTROLLER.
    !***********************************************************

    ! Margin around TacTipServer's wsMin/wsMax (mm): the software check refuses
    ! targets at the box, the zone stops the arm just beyond it.
    CONST num WZ_MARGIN := 10;
    VAR wztemporary tacTipZone;

    PROC TacTipDefineWorldZones()
        VAR shapedata volume;
        VAR pos low;
        VAR pos high;
        low := [wsMin.x - WZ_MARGIN, wsMin.y - WZ_MARGIN, wsMin.z - WZ_MARGIN];
        high := [wsMax.x + WZ_MARGIN, wsMax.y + WZ_MARGIN, wsMax.z + WZ_MARGIN];
        ! \Outside: the zone is everything outside the box, so entering it stops the arm
        WZBoxDef \Outside, volume, low, high;
        WZLimSup \Temp, tacTipZone, volume;
        TPWrite "TacTipServer: world zone active around the workspace box";
    ENDPROC
ENDMODULE
